// Restarts and pauses of the aggregator with real processes: a new
// aggregator run numbers its calibration epochs from 1 again, and its
// windows must be located with its own snapshots, never with the dead run's
// (which the locator still holds); a paused and resumed aggregator sends a
// burst of windows whose exact epochs must all arrive.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <fstream>
#include <optional>
#include <regex>
#include <set>
#include <thread>

#include "pipeline_support.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

class RestartTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = scratch_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    domain_ = std::to_string(own_domain());
    site_ = std::string(LANDMARC_SITES_DIR) + "/paper-standard-rssi.json";
  }
  // Every process on UDP: a killed participant's shared-memory port would
  // swallow what peers send to its successor (docs/services.md).
  Process start(const std::string& name, const std::string& id, std::vector<std::string> extra) {
    std::vector<std::string> args{"--site",      site_, "--domain",       domain_,
                                  "--id",        id,    "--qos-profiles", LANDMARC_QOS_FILE,
                                  "--transport", "udp"};
    args.insert(args.end(), extra.begin(), extra.end());
    return Process(service(name), args, dir_ / (id + "-" + std::to_string(++starts_) + ".log"));
  }
  fs::path dir_;
  std::string domain_, site_;
  int starts_ = 0;
};

std::size_t count_of(const std::string& text, const std::string& what) {
  std::size_t n = 0;
  for (auto at = text.find(what); at != std::string::npos; at = text.find(what, at + 1)) ++n;
  return n;
}

TEST_F(RestartTest, NewAggregatorRunsCalibrationIsUsedAndPausesLoseNoEpoch) {
  auto aggregator = start("landmarc-aggregator", "agg", {"--window", "15"});
  auto locator = start("landmarc-locator", "loc", {});
  Process checker(LANDMARC_CHECKER,
                  {"--site", site_, "--domain", domain_, "--qos-profiles", LANDMARC_QOS_FILE,
                   "--transport", "udp", "--duration", "19"},
                  dir_ / "checker.log");
  std::this_thread::sleep_for(1500ms);
  // 60x real time, 15 s windows: a window (and an epoch) every 0.25 s.
  auto gateway =
      start("landmarc-gateway", "gw", {"--source", "sim", "--speed", "60", "--seed", "3"});
  std::this_thread::sleep_for(5s);  // some 20 epochs of the first run

  ASSERT_TRUE(aggregator.signal(SIGKILL));
  aggregator.wait(10s);
  auto restarted = start("landmarc-aggregator", "agg", {"--window", "15"});
  std::this_thread::sleep_for(5s);

  ASSERT_TRUE(restarted.signal(SIGSTOP));
  std::this_thread::sleep_for(2s);
  ASSERT_TRUE(restarted.signal(SIGCONT));
  std::this_thread::sleep_for(4s);

  EXPECT_EQ(gateway.stop(), 0) << gateway.log();
  // The independent check: every estimate is LANDMARC on its window's
  // vector with the snapshot of its own run and epoch.
  ASSERT_EQ(checker.wait(60s), std::optional<int>(0)) << checker.log();
  std::smatch c;
  const std::string checked = checker.log();
  ASSERT_TRUE(std::regex_search(
      checked, c, std::regex("checked ([0-9]+) mismatched ([0-9]+) unmatched ([0-9]+)")))
      << checked;
  EXPECT_GT(std::stoull(c[1]), 100u) << checked;
  EXPECT_EQ(c[2], "0") << checked;
  EXPECT_EQ(restarted.stop(), 0) << restarted.log();
  EXPECT_EQ(locator.stop(), 0) << locator.log();
  const std::string log = locator.log();
  // Both runs' snapshots were taken as what they are.
  EXPECT_EQ(count_of(log, "calibration from aggregator run"), 2u) << log;
  // No window was located with another epoch than its own, and none was
  // dropped for want of its run's calibration.
  EXPECT_EQ(count_of(log, "unavailable, using epoch"), 0u) << log;
  EXPECT_EQ(count_of(log, "no calibration of aggregator run"), 0u) << log;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(log, m, std::regex("([0-9]+) estimates published"))) << log;
  const auto total = std::stoull(m[1]);
  ASSERT_TRUE(std::regex_search(log, m, std::regex("([0-9]+) with a newer epoch"))) << log;
  EXPECT_EQ(m[1], "0");
  // Estimates continued after the restart: the stop line counts all of
  // them, and the restarted aggregator sent a good share.
  const std::string agg_log = restarted.log();
  std::smatch a;
  ASSERT_TRUE(std::regex_search(agg_log, a, std::regex("([0-9]+) windows"))) << agg_log;
  EXPECT_GT(std::stoull(a[1]), 10u) << agg_log;
  EXPECT_GT(total, 0u);
}

// The number in the last line of `log` matching `pattern` (one group).
std::optional<std::uint64_t> last_number(const std::string& log, const std::string& pattern) {
  std::optional<std::uint64_t> out;
  const std::regex re(pattern);
  for (auto it = std::sregex_iterator(log.begin(), log.end(), re); it != std::sregex_iterator();
       ++it)
    out = std::stoull((*it)[1]);
  return out;
}

// kill -9 of a monitor with --state: its successor starts from exactly the
// figures last saved, goes on counting, and counts nothing twice (an
// independent monitor that ran throughout counted at least as many).
TEST_F(RestartTest, MonitorWithAStateFileContinuesItsFiguresAfterKill9) {
  const std::string state = (dir_ / "monitor.state").string();
  const std::vector<std::string> monitor_args{
      "--window",         "15",  "--report-period", "0.2",
      "--summary-period", "0.2", "--log-level",     "debug"};
  auto with_state = [&] {
    auto a = monitor_args;
    a.insert(a.end(), {"--state", state});
    return a;
  };
  auto aggregator = start("landmarc-aggregator", "agg", {"--window", "15"});
  auto locator = start("landmarc-locator", "loc", {});
  auto monitor = start("landmarc-monitor", "mon", with_state());
  auto independent = start("landmarc-monitor", "independent", monitor_args);
  std::this_thread::sleep_for(1500ms);
  auto gateway = start("landmarc-gateway", "gw",
                       {"--source", "sim", "--speed", "60", "--seed", "4", "--wait-readers", "3"});
  std::this_thread::sleep_for(6s);
  ASSERT_TRUE(monitor.signal(SIGKILL));
  monitor.wait(10s);
  const auto saved = last_number(monitor.log(), "state saved: all ([0-9]+)");
  ASSERT_TRUE(saved && *saved > 0) << monitor.log();

  auto restarted = start("landmarc-monitor", "mon", with_state());
  std::this_thread::sleep_for(5s);
  EXPECT_EQ(gateway.stop(), 0) << gateway.log();
  std::this_thread::sleep_for(2s);
  EXPECT_EQ(restarted.stop(), 0) << restarted.log();
  EXPECT_EQ(independent.stop(), 0) << independent.log();
  const auto restored = last_number(restarted.log(), "restored from .*: all ([0-9]+) estimates");
  ASSERT_TRUE(restored) << restarted.log();
  EXPECT_EQ(*restored, *saved);
  const auto final_count = last_number(restarted.log(), "accuracy all: ([0-9]+) mean");
  const auto independent_count = last_number(independent.log(), "accuracy all: ([0-9]+) mean");
  ASSERT_TRUE(final_count && independent_count) << restarted.log() << independent.log();
  EXPECT_GT(*final_count, *saved);              // it went on counting
  EXPECT_LE(*final_count, *independent_count);  // and counted nothing twice
}

}  // namespace
}  // namespace landmarc::test
