// Chaos: the whole system with real processes — a simulating gateway at 60x
// real time, two aggregators of one run (hot standby), two locators (the
// standby weaker), a monitor — and each service in turn killed with SIGKILL
// (then restarted, as a supervisor would) and paused with SIGSTOP/SIGCONT.
// An independent subscriber (chaos_checker) recomputes every window from the
// detections alone and counts, per window, the tags estimated exactly once,
// lost, estimated twice, or estimated with anything but their window's exact
// answer. Each window is charged to the fault during which its last
// detection arrived; the table of windows lost per fault is printed.
//
// What must hold: nothing is ever falsified (no mismatch anywhere), and no
// fault of any service loses or duplicates a window: the locators' standby
// fills the windows a lost owner left, and a restarted or resumed owner
// takes its tags back at a window boundary (docs/services.md, "Hot
// standby").

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <optional>
#include <regex>
#include <sstream>
#include <thread>

#include "pipeline_support.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

std::uint64_t wall_ns() {
  return static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                        std::chrono::system_clock::now().time_since_epoch())
                                        .count());
}

struct Service {
  std::string label;  // what the table calls it
  std::string program;
  std::vector<std::string> args;
  std::optional<Process> process;
  int starts = 0;
};

struct Phase {
  std::string service, fault;
  std::uint64_t from_ns = 0;
};

struct Tally {
  std::size_t windows = 0, expected = 0, once = 0, lost = 0, duplicated = 0, mismatched = 0;
};

TEST(Chaos, EveryWindowOnceAndExactThroughKillsAndPausesOfEachService) {
  const auto dir = scratch_dir("chaos");
  const std::string domain = std::to_string(own_domain());
  const std::string site = std::string(LANDMARC_SITES_DIR) + "/paper-standard-rssi.json";
  const std::vector<std::string> common{
      "--site",          site,          "--domain", domain, "--qos-profiles",
      LANDMARC_QOS_FILE, "--transport", "udp"};
  auto start = [&](Service& s) {
    std::vector<std::string> args = common;
    args.insert(args.end(), s.args.begin(), s.args.end());
    s.process.reset();
    s.process.emplace(s.program, args, dir / fmt::format("{}-{}.log", s.label, ++s.starts));
  };
  const std::string run = std::to_string(wall_ns());
  const std::string origin = fmt::format("{:.3f}", static_cast<double>(wall_ns()) / 1e9);
  Service checker{"checker", LANDMARC_CHAOS_CHECKER, {"--window", "15"}, std::nullopt, 0};
  std::vector<Service> services;
  services.reserve(6);
  auto add = [&](std::string label, std::string program, std::vector<std::string> args) {
    services.push_back({std::move(label), std::move(program), std::move(args), std::nullopt, 0});
  };
  add("aggregator", service("landmarc-aggregator"),
      {"--id", "agg-1", "--window", "15", "--run-id", run});
  add("aggregator-standby", service("landmarc-aggregator"),
      {"--id", "agg-2", "--window", "15", "--run-id", run});
  add("locator", service("landmarc-locator"), {"--id", "loc-1", "--strength", "1"});
  add("locator-standby", service("landmarc-locator"), {"--id", "loc-2", "--strength", "0"});
  add("monitor", service("landmarc-monitor"), {"--id", "mon", "--window", "15"});
  // Two aggregators, the monitor and the checker read the detections.
  add("gateway", service("landmarc-gateway"),
      {"--id", "gw", "--source", "sim", "--speed", "60", "--seed", "5", "--clock-origin", origin,
       "--wait-readers", "4"});
  start(checker);
  for (auto& s : services) start(s);

  // 60x real time and 15 s windows: a window every 0.25 s.
  std::vector<Phase> phases{{"(none)", "(warm-up)", 0}};
  std::this_thread::sleep_for(5s);
  const std::vector<std::string> order{"gateway", "aggregator",      "aggregator-standby",
                                       "locator", "locator-standby", "monitor"};
  for (const auto& name : order) {
    auto& s = *std::find_if(services.begin(), services.end(),
                            [&](const Service& x) { return x.label == name; });
    phases.push_back({name, "kill -9", wall_ns()});
    ASSERT_TRUE(s.process->signal(SIGKILL)) << name;
    ASSERT_TRUE(s.process->wait(10s)) << name;
    std::this_thread::sleep_for(1s);  // a supervisor's back-off
    start(s);
    std::this_thread::sleep_for(4s);
    // Longer than the aggregator's 2 s lease: the others drop it.
    phases.push_back({name, "SIGSTOP 3 s", wall_ns()});
    ASSERT_TRUE(s.process->signal(SIGSTOP)) << name;
    std::this_thread::sleep_for(3s);
    ASSERT_TRUE(s.process->signal(SIGCONT)) << name;
    std::this_thread::sleep_for(4s);
  }
  auto& gateway = services.back();
  EXPECT_EQ(gateway.process->stop(), 0) << gateway.process->log();
  std::this_thread::sleep_for(2s);
  ASSERT_TRUE(checker.process->signal(SIGTERM));
  ASSERT_EQ(checker.process->wait(120s), std::optional<int>(0)) << checker.process->log();
  for (auto& s : services) EXPECT_EQ(s.process->stop(), 0) << s.label << s.process->log();

  // Charge each window to the phase its last detection arrived in.
  const std::string out = checker.process->log();
  std::map<std::size_t, Tally> tally;
  const std::regex line(
      "window (-?[0-9]+) rx_ns ([0-9]+) expected ([0-9]+) once ([0-9]+) lost ([0-9]+) "
      "duplicated ([0-9]+) mismatched ([0-9]+)");
  for (auto it = std::sregex_iterator(out.begin(), out.end(), line); it != std::sregex_iterator();
       ++it) {
    const auto& m = *it;
    const auto rx = std::stoull(m[2]);
    std::size_t p = 0;
    while (p + 1 < phases.size() && phases[p + 1].from_ns <= rx) ++p;
    auto& t = tally[p];
    ++t.windows;
    t.expected += std::stoull(m[3]);
    t.once += std::stoull(m[4]);
    t.lost += std::stoull(m[5]);
    t.duplicated += std::stoull(m[6]);
    t.mismatched += std::stoull(m[7]);
  }
  std::ostringstream table;
  table << "| service | fault | windows | tag-windows | once | lost | duplicated | not exact |\n"
        << "|---|---|---:|---:|---:|---:|---:|---:|\n";
  for (std::size_t p = 0; p < phases.size(); ++p) {
    const auto& t = tally[p];
    table << fmt::format("| {} | {} | {} | {} | {} | {} | {} | {} |\n", phases[p].service,
                         phases[p].fault, t.windows, t.expected, t.once, t.lost, t.duplicated,
                         t.mismatched);
  }
  std::printf("%s", table.str().c_str());
  std::fflush(stdout);

  std::size_t windows = 0;
  for (std::size_t p = 0; p < phases.size(); ++p) {
    const auto& t = tally[p];
    windows += t.windows;
    EXPECT_EQ(t.mismatched, 0u) << phases[p].service << " " << phases[p].fault << "\n" << out;
    EXPECT_EQ(t.lost, 0u) << phases[p].service << " " << phases[p].fault << "\n" << table.str();
    // At start-up the two locators may both publish a tag's first window
    // (neither sees the other before it publishes, and the standby's
    // estimate may arrive before the stronger one takes the tag).
    if (p == 0) continue;
    EXPECT_EQ(t.duplicated, 0u) << phases[p].service << " " << phases[p].fault << "\n"
                                << table.str();
  }
  EXPECT_GT(windows, 100u) << out;
}

}  // namespace
}  // namespace landmarc::test
