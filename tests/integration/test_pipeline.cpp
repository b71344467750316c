// The services as real processes on a DDS domain of their own: replayed
// readings through gateway -> aggregator (tumbling) -> locator must give
// exactly `landmarc locate --window W`; the monitor's figures must be
// `landmarc evaluate`'s; the simulator-fed pipeline must estimate every
// tracking tag of the paper's standard placement.

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <fstream>

#include "pipeline_support.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;

struct Replay {
  std::string site, readings, truth;
  double window;
};

class PipelineTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = scratch_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    domain_ = std::to_string(own_domain());
  }
  void TearDown() override {
    // Shared-memory segments of killed participants would linger otherwise.
    std::system("fastdds shm clean >/dev/null 2>&1");
  }
  std::vector<std::string> common(const std::string& site, const std::string& id) {
    return {"--site", site, "--domain", domain_, "--id", id, "--qos-profiles", LANDMARC_QOS_FILE};
  }
  Process start(const std::string& name, std::vector<std::string> args, const std::string& log) {
    return Process(service(name), args, dir_ / log);
  }

  // Replays `r` through the pipeline and checks it against the offline CLI.
  void online_equals_offline(const Replay& r) {
    const std::string w = fmt::format("{}", r.window);
    ASSERT_EQ(run(LANDMARC_CLI,
                  {"locate", "--site", r.site, "--readings", r.readings, "--window", w, "--out",
                   (dir_ / "offline.csv").string()},
                  dir_ / "locate.log"),
              0);
    const auto offline = read_estimates(dir_ / "offline.csv").estimates;
    ASSERT_FALSE(offline.empty());

    auto args = [&](const std::string& id, std::vector<std::string> extra) {
      auto a = common(r.site, id);
      a.insert(a.end(), extra.begin(), extra.end());
      return a;
    };
    // Three tags per signals sample: windows arrive in chunks and must still
    // give exactly the offline answers.
    auto aggregator = start("landmarc-aggregator",
                            args("agg", {"--window", w, "--tags-per-sample", "3"}), "agg.log");
    auto locator = start("landmarc-locator", args("loc-1", {}), "loc.log");
    std::vector<std::string> monitor_args{"--window", w, "--report-period", "0.2"};
    if (!r.truth.empty()) {
      monitor_args.push_back("--truth");
      monitor_args.push_back(r.truth);
    }
    auto monitor = start("landmarc-monitor", args("mon", monitor_args), "mon.log");
    Process recorder(
        LANDMARC_RECORDER,
        {"--domain", domain_, "--qos-profiles", LANDMARC_QOS_FILE, "--out",
         (dir_ / "online.csv").string(), "--accuracy-out", (dir_ / "accuracy.jsonl").string(),
         "--expect", std::to_string(offline.size()), "--timeout", "90"},
        dir_ / "recorder.log");
    wait_until_matched(recorder);
    auto gateway = start("landmarc-gateway",
                         args("gw", {"--source", "replay", "--readings", r.readings, "--speed",
                                     "max", "--wait-readers", "2"}),  // aggregator and monitor
                         "gw.log");
    ASSERT_EQ(gateway.wait(std::chrono::seconds(90)), std::optional<int>(0)) << gateway.log();
    const auto recorded = recorder.wait(std::chrono::seconds(100));
    ASSERT_EQ(recorded, std::optional<int>(0))
        << recorder.log() << aggregator.log() << locator.log();
    expect_same_estimates(dir_ / "offline.csv", dir_ / "online.csv");
    // Every service stops cleanly on SIGTERM.
    EXPECT_EQ(locator.stop(), 0) << locator.log();
    EXPECT_EQ(aggregator.stop(), 0) << aggregator.log();
    if (!r.truth.empty()) check_accuracy(r);
    EXPECT_EQ(monitor.stop(), 0) << monitor.log();
  }

  void check_accuracy(const Replay& r) {
    const auto evaluate_log = dir_ / "evaluate.json";
    ASSERT_EQ(run("/bin/sh",
                  {"-c", fmt::format("'{}' evaluate --site '{}' --readings '{}' --truth '{}' "
                                     "--window {} --json > '{}'",
                                     LANDMARC_CLI, r.site, r.readings, r.truth, r.window,
                                     evaluate_log.string())},
                  dir_ / "evaluate.log"),
              0);
    std::ifstream ef(evaluate_log);
    const auto offline = nlohmann::json::parse(ef);
    // Once the monitor has seen every estimate (it reports every 0.2 s), a
    // late-joining subscriber gets its newest report per scope
    // (TRANSIENT_LOCAL, KEEP_LAST 1).
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    Process recorder(LANDMARC_RECORDER,
                     {"--domain", domain_, "--qos-profiles", LANDMARC_QOS_FILE, "--out",
                      (dir_ / "late.csv").string(), "--accuracy-out",
                      (dir_ / "accuracy-late.jsonl").string(), "--timeout", "3"},
                     dir_ / "recorder-late.log");
    recorder.wait(std::chrono::seconds(20));
    std::ifstream mf(dir_ / "accuracy-late.jsonl");
    std::string line;
    std::optional<nlohmann::json> all;
    while (std::getline(mf, line)) {
      auto j = nlohmann::json::parse(line);
      if (j["scope"] == "all") all = j;
    }
    ASSERT_TRUE(all) << "no AccuracyReport for scope all";
    EXPECT_EQ((*all)["count"], offline["count"]);
    for (const char* k : {"mean_m", "p50_m", "p90_m", "max_m"})
      EXPECT_NEAR((*all)[k].get<double>(), offline[k].get<double>(), 1e-9) << k;
  }

  // The recorder has discovered the locator; discovery between the other
  // services (started at the same time) is given two more seconds.
  static void wait_until_matched(Process& recorder) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (recorder.log().find("matched") == std::string::npos &&
           std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    std::this_thread::sleep_for(std::chrono::seconds(2));
  }

  fs::path dir_;
  std::string domain_;
};

TEST_F(PipelineTest, OnlineEqualsOfflineOnHandMadePowerLevelSite) {
  online_equals_offline({LANDMARC_FIXTURES "/small-power.json",
                         LANDMARC_FIXTURES "/small-power-readings.csv",
                         LANDMARC_FIXTURES "/small-power-truth.csv", 15});
}

TEST_F(PipelineTest, OnlineEqualsOfflineOnPaperStandardPlacement) {
  const std::string site = LANDMARC_SITES_DIR "/paper-standard.json";
  const auto readings = (dir_ / "readings.csv").string(), truth = (dir_ / "truth.csv").string();
  ASSERT_EQ(run(LANDMARC_CLI,
                {"simulate", "--site", site, "--duration", "7200", "--seed", "11", "--readings",
                 readings, "--truth", truth},
                dir_ / "simulate.log"),
            0);
  online_equals_offline({site, readings, truth, 240});
}

TEST_F(PipelineTest, SimulatedPaperTestbedEstimatesAllTrackingTags) {
  const std::string site = LANDMARC_SITES_DIR "/paper-standard.json";
  auto args = [&](const std::string& id, std::vector<std::string> extra) {
    auto a = common(site, id);
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  auto aggregator = start("landmarc-aggregator", args("agg", {"--window", "240"}), "agg.log");
  auto locator = start("landmarc-locator", args("loc-1", {}), "loc.log");
  auto monitor = start("landmarc-monitor",
                       args("mon", {"--window", "240", "--report-period", "0.2"}), "mon.log");
  Process recorder(LANDMARC_RECORDER,
                   {"--domain", domain_, "--qos-profiles", LANDMARC_QOS_FILE, "--out",
                    (dir_ / "online.csv").string(), "--accuracy-out",
                    (dir_ / "accuracy.jsonl").string(), "--idle", "3", "--timeout", "60"},
                   dir_ / "recorder.log");
  wait_until_matched(recorder);
  // Five scan cycles of site time at 240x real time: about 5 s.
  auto gateway = start("landmarc-gateway",
                       args("gw", {"--source", "sim", "--speed", "240", "--duration", "1200",
                                   "--seed", "3", "--wait-readers", "2"}),
                       "gw.log");

  ASSERT_EQ(gateway.wait(std::chrono::seconds(60)), std::optional<int>(0)) << gateway.log();
  ASSERT_EQ(recorder.wait(std::chrono::seconds(70)), std::optional<int>(0)) << recorder.log();
  const auto estimates = read_estimates(dir_ / "online.csv").estimates;
  std::map<std::string, std::size_t> per_tag;
  for (const auto& e : estimates) ++per_tag[e.tag_id];
  for (int t = 1; t <= 8; ++t)
    EXPECT_GE(per_tag[fmt::format("T{}", t)], 3u) << "tracking tag T" << t;
  EXPECT_EQ(per_tag.size(), 8u);
  // Accuracy in the range the paper reports for this placement (about 1 m,
  // rarely beyond 2 m): a sanity bound, the exact figures are tested above.
  std::ifstream mf(dir_ / "accuracy.jsonl");
  std::string line;
  bool have_all = false, have_loo = false;
  while (std::getline(mf, line)) {
    auto j = nlohmann::json::parse(line);
    if (j["scope"] == "all") {
      have_all = true;
      EXPECT_GE(j["count"].get<int>(), 24);
      EXPECT_LT(j["mean_m"].get<double>(), 2.0);
    }
    if (j["scope"] == "reference-loo") have_loo = true;
  }
  EXPECT_TRUE(have_all) << monitor.log();
  EXPECT_TRUE(have_loo) << monitor.log();
}

TEST_F(PipelineTest, BadConfigurationExitsWithStatus2) {
  const std::string site = LANDMARC_FIXTURES "/small-power.json";
  EXPECT_EQ(run(service("landmarc-aggregator"), {"--site", site, "--window", "-1"}, dir_ / "a.log"),
            2);
  EXPECT_EQ(run(service("landmarc-gateway"),
                {"--site", site, "--source", "replay", "--domain", domain_}, dir_ / "b.log"),
            2);
  EXPECT_EQ(run(service("landmarc-locator"),
                {"--site", site, "--shard", "3/2", "--domain", domain_}, dir_ / "c.log"),
            2);
  EXPECT_EQ(run(service("landmarc-monitor"), {"--site", "/nonexistent.json"}, dir_ / "d.log"), 2);
  EXPECT_EQ(run(service("landmarc-locator"),
                {"--site", site, "--qos-profiles", "/nonexistent.xml", "--domain", domain_},
                dir_ / "e.log"),
            2);
  EXPECT_EQ(run(service("landmarc-gateway"), {"--help"}, dir_ / "f.log"), 0);
}

}  // namespace
}  // namespace landmarc::test
