// Locator failover, planned swap and sharding with real processes. An
// independent subscriber (location_recorder --arrivals) logs every sample
// of landmarc/locations with its arrival time; the tests read that log.
//
// The simulated RSSI testbed runs at 60x real time with 15 s windows, so
// every tag is estimated every 0.25 s of wall time: that is the "normal
// update interval" the bounds below are stated in, measured before each
// event rather than assumed.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <fstream>
#include <map>
#include <regex>
#include <set>
#include <thread>

#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/site.hpp"
#include "pipeline_support.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

struct Arrival {
  std::uint64_t mono_ns;
  std::string tag;
  std::uint64_t stamp_ns;
  std::string locator;
};

std::uint64_t mono_now() {
  timespec t{};
  clock_gettime(CLOCK_MONOTONIC, &t);
  return static_cast<std::uint64_t>(t.tv_sec) * 1'000'000'000ull +
         static_cast<std::uint64_t>(t.tv_nsec);
}

std::vector<Arrival> read_arrivals(const fs::path& file) {
  std::vector<Arrival> out;
  std::ifstream in(file);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    std::stringstream s(line);
    std::string mono, tag, stamp, locator;
    if (!std::getline(s, mono, ',') || !std::getline(s, tag, ',') || !std::getline(s, stamp, ',') ||
        !std::getline(s, locator))
      continue;  // a line being written right now
    out.push_back({std::stoull(mono), tag, std::stoull(stamp), locator});
  }
  return out;
}

std::map<std::string, std::vector<Arrival>> by_tag(const std::vector<Arrival>& all) {
  std::map<std::string, std::vector<Arrival>> out;
  for (const auto& a : all) out[a.tag].push_back(a);
  return out;
}

// Largest time between consecutive samples of one tag that arrived in
// [from, to), counting the last one before `from` too.
double largest_gap_s(const std::vector<Arrival>& tag, std::uint64_t from, std::uint64_t to) {
  double gap = 0;
  for (std::size_t i = 1; i < tag.size(); ++i) {
    if (tag[i].mono_ns < from || tag[i].mono_ns >= to) continue;
    gap = std::max(gap, static_cast<double>(tag[i].mono_ns - tag[i - 1].mono_ns) / 1e9);
  }
  return gap;
}

std::set<std::string> locators_between(const std::vector<Arrival>& tag, std::uint64_t from,
                                       std::uint64_t to) {
  std::set<std::string> out;
  for (const auto& a : tag)
    if (a.mono_ns >= from && a.mono_ns < to) out.insert(a.locator);
  return out;
}

std::uint64_t seconds(double s) { return static_cast<std::uint64_t>(s * 1e9); }

class SwapTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = scratch_dir(::testing::UnitTest::GetInstance()->current_test_info()->name());
    domain_ = std::to_string(own_domain());
    site_ = std::string(LANDMARC_SITES_DIR) + "/paper-standard-rssi.json";
    for (const auto& t : load_site(site_).tracking_tags) tags_.insert(t.id);
  }
  void TearDown() override { std::system("fastdds shm clean >/dev/null 2>&1"); }

  std::vector<std::string> common(const std::string& id) {
    return {"--site", site_, "--domain", domain_, "--id", id, "--qos-profiles", LANDMARC_QOS_FILE};
  }
  Process start(const std::string& name, const std::string& id, std::vector<std::string> extra) {
    auto args = common(id);
    args.insert(args.end(), extra.begin(), extra.end());
    if (name == "landmarc-locator")
      args.insert(args.end(), locator_extra_.begin(), locator_extra_.end());
    return Process(service(name), args, dir_ / (id + "-" + std::to_string(++starts_) + ".log"));
  }
  Process recorder(double duration_s) {
    return Process(LANDMARC_RECORDER,
                   {"--domain", domain_, "--qos-profiles", LANDMARC_QOS_FILE, "--out",
                    (dir_ / "recorded.csv").string(), "--arrivals", arrivals().string(),
                    "--duration", fmt::format("{}", duration_s), "--timeout", "600"},
                   dir_ / "recorder.log");
  }
  // The simulated testbed: 60x real time, one window every 0.25 s.
  Process gateway() {
    return start("landmarc-gateway", "gw", {"--source", "sim", "--speed", "60", "--seed", "5"});
  }
  Process aggregator() { return start("landmarc-aggregator", "agg", {"--window", "15"}); }
  fs::path arrivals() const { return dir_ / "arrivals.csv"; }

  // Aggregator, an owner (strength 10), a standby (5), the recorder, then
  // the simulating gateway.
  struct Running {
    Process aggregator, owner, standby, recorder, gateway;
  };
  Running owner_and_standby(const std::string& owner) {
    auto agg = aggregator();
    auto own = start("landmarc-locator", owner, {"--strength", "10"});
    auto standby = start("landmarc-locator", "standby", {"--strength", "5"});
    auto rec = recorder(600);
    std::this_thread::sleep_for(1500ms);
    return {std::move(agg), std::move(own), std::move(standby), std::move(rec), gateway()};
  }

  // Waits until the newest sample of every tracking tag came from `locator`.
  bool wait_all_from(const std::string& locator, std::chrono::seconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (std::chrono::steady_clock::now() < deadline) {
      std::map<std::string, std::string> newest;
      for (const auto& a : read_arrivals(arrivals())) newest[a.tag] = a.locator;
      std::size_t n = 0;
      for (const auto& t : tags_) n += newest.count(t) && newest[t] == locator;
      if (n == tags_.size()) return true;
      std::this_thread::sleep_for(100ms);
    }
    return false;
  }

  // kill -9 of the owner, its restart stronger, then weaker (below).
  void kill_restart_and_check();

  fs::path dir_;
  std::string domain_, site_;
  std::set<std::string> tags_;
  int starts_ = 0;
  std::vector<std::string> locator_extra_;  // more arguments for every locator
};

// kill -9 of the owner: the standby's estimates reach an independent
// subscriber within 1 s plus one update interval. A restarted owner with the
// higher strength regains its tags; restarted weaker, it leaves them to the
// standby.
void SwapTest::kill_restart_and_check() {
  auto [agg, primary, standby, rec, gw] = owner_and_standby("primary");
  ASSERT_TRUE(wait_all_from("primary", 30s)) << "the primary never owned every tag";
  std::this_thread::sleep_for(2s);

  const auto t_kill = mono_now();
  primary.signal(SIGKILL);
  primary.wait(5s);
  std::this_thread::sleep_for(3s);
  const auto t_restart = mono_now();
  auto again = start("landmarc-locator", "primary", {"--strength", "10"});
  // A new process needs a few seconds to start and be discovered.
  EXPECT_TRUE(wait_all_from("primary", 30s)) << "the restarted primary never regained every tag";
  const auto t_back = mono_now();
  std::this_thread::sleep_for(2s);
  const auto t_stop = mono_now();
  EXPECT_EQ(again.stop(), 0);
  auto weaker = start("landmarc-locator", "primary", {"--strength", "1"});
  std::this_thread::sleep_for(7s);
  const auto t_end = mono_now();
  EXPECT_EQ(weaker.stop(), 0);
  EXPECT_EQ(rec.stop(), 0);
  // The weaker one did publish (and was ignored by the subscriber).
  std::smatch published;
  const std::string weaker_log = weaker.log();
  ASSERT_TRUE(std::regex_search(weaker_log, published, std::regex("([0-9]+) estimates published")))
      << weaker_log;
  EXPECT_GT(std::stoul(published[1]), 0u) << weaker_log;

  const auto tags = by_tag(read_arrivals(arrivals()));
  ASSERT_EQ(tags.size(), tags_.size());
  for (const auto& [id, trace] : tags) {
    const double normal = largest_gap_s(trace, t_kill - seconds(2), t_kill);
    EXPECT_GT(normal, 0) << id;
    EXPECT_LT(normal, 0.6) << id << ": the steady stream is slower than it should be";
    const double failover = largest_gap_s(trace, t_kill, t_restart);
    EXPECT_LE(failover, 1.0 + normal)
        << id << ": largest gap after kill -9 " << failover << " s (normal " << normal << " s)";
    EXPECT_EQ(locators_between(trace, t_kill + seconds(1.2), t_restart),
              std::set<std::string>{"standby"})
        << id;
    // The stronger owner, back, takes the tag again ...
    EXPECT_EQ(locators_between(trace, t_back, t_stop), std::set<std::string>{"primary"}) << id;
    // ... and restarted weaker than the standby, it does not.
    EXPECT_EQ(locators_between(trace, t_end - seconds(2.5), t_end),
              std::set<std::string>{"standby"})
        << id;
  }
}

TEST_F(SwapTest, KilledOwnerFailsOverToStandbyAndRestartedOwnerRegainsOrYields) {
  kill_restart_and_check();
}

// The same with each locator's tags split over three writers (as on a big
// site): ownership is per tag, so failover and regaining work tag by tag.
TEST_F(SwapTest, TagsSplitOverSeveralWritersFailOverAndComeBackTheSame) {
  locator_extra_ = {"--writers", "3"};
  kill_restart_and_check();
  // Every locator started had its three writers.
  std::size_t started = 0;
  for (const auto& entry : fs::directory_iterator(dir_)) {
    const auto name = entry.path().filename().string();
    if (name.rfind("primary-", 0) != 0 && name.rfind("standby-", 0) != 0) continue;
    std::ifstream in(entry.path());
    const std::string log((std::istreambuf_iterator<char>(in)), {});
    EXPECT_NE(log.find("3 writers)"), std::string::npos) << name << ": " << log;
    ++started;
  }
  EXPECT_EQ(started, 4u);  // primary, standby, primary again, primary weaker
}

// A swap while no signals flow (the gateway paused): the new locator holds
// nothing when the old one yields, so the old one must stay (silent, still
// the owner) until the new one has published a window of its own; else the
// standby would own the tags for a while and windows would arrive twice.
TEST_F(SwapTest, SwapWhileNoSignalsFlowKeepsTheOldOneUntilTheNewOnePublishes) {
  auto [agg, old_one, standby, rec, gw] = owner_and_standby("loc-old");
  ASSERT_TRUE(wait_all_from("loc-old", 30s)) << "the old locator never owned every tag";
  gw.signal(SIGSTOP);
  std::this_thread::sleep_for(1s);
  Process swap(LANDMARC_CLI,
               {"swap-locator", "--site", site_, "--domain", domain_, "--qos-profiles",
                LANDMARC_QOS_FILE, "--old", "loc-old", "--new", "loc-new", "--log",
                (dir_ / "loc-new.log").string(), "--timeout", "40"},
               dir_ / "swap.log");
  // The handshake takes well under a second; the old one must still run.
  std::this_thread::sleep_for(3s);
  EXPECT_FALSE(old_one.wait(0s).has_value())
      << "the old locator left before the new one published anything";
  const auto t_resume = mono_now();
  gw.signal(SIGCONT);
  EXPECT_EQ(swap.wait(60s), std::optional<int>(0)) << swap.log();
  EXPECT_EQ(old_one.wait(10s), std::optional<int>(0)) << "the old locator did not exit by itself";
  std::this_thread::sleep_for(2s);
  const auto t_end = mono_now();
  EXPECT_EQ(rec.stop(), 0);
  std::smatch m;
  const std::string swap_output = swap.log();
  if (std::regex_search(swap_output, m, std::regex("\\(pid ([0-9]+)\\)"))) {
    const pid_t new_pid = std::stoi(m[1]);
    ::kill(new_pid, SIGTERM);
    for (int i = 0; i < 100 && ::kill(new_pid, 0) == 0; ++i) std::this_thread::sleep_for(50ms);
  }

  const auto all = read_arrivals(arrivals());
  std::map<std::pair<std::string, std::uint64_t>, int> windows;
  for (const auto& a : all)
    if (a.mono_ns >= t_resume) ++windows[{a.tag, a.stamp_ns}];
  ASSERT_FALSE(windows.empty()) << "no estimate after the gateway resumed";
  for (const auto& [key, n] : windows)
    EXPECT_EQ(n, 1) << key.first << " window " << key.second << " arrived " << n << " times";
  for (const auto& [id, trace] : by_tag(all)) {
    const auto from = locators_between(trace, t_resume, t_end);
    EXPECT_EQ(from.count("standby"), 0u) << id << ": the standby took over during the swap";
    EXPECT_EQ(from.count("loc-new"), 1u) << id;
  }
}

// landmarc swap-locator: no gap beyond the normal update interval plus
// 100 ms, no estimate of a window twice, no window missing, and the old
// instance exits by itself.
TEST_F(SwapTest, PlannedSwapLosesNothingAndDuplicatesNothing) {
  auto [agg, old_one, standby, rec, gw] = owner_and_standby("loc-old");
  ASSERT_TRUE(wait_all_from("loc-old", 30s)) << "the old locator never owned every tag";
  std::this_thread::sleep_for(2s);

  const auto t_swap = mono_now();
  const int rc = run(LANDMARC_CLI,
                     {"swap-locator", "--site", site_, "--domain", domain_, "--qos-profiles",
                      LANDMARC_QOS_FILE, "--old", "loc-old", "--new", "loc-new", "--log",
                      (dir_ / "loc-new.log").string(), "--timeout", "40"},
                     dir_ / "swap.log", 60);
  const auto t_swapped = mono_now();
  std::ifstream swap_log(dir_ / "swap.log");
  const std::string swap_output((std::istreambuf_iterator<char>(swap_log)), {});
  std::smatch m;
  pid_t new_pid = -1;
  if (std::regex_search(swap_output, m, std::regex("\\(pid ([0-9]+)\\)")))
    new_pid = std::stoi(m[1]);
  EXPECT_EQ(rc, 0) << swap_output;
  EXPECT_NE(swap_output.find("estimates of one window from both: 0"), std::string::npos)
      << swap_output;
  const auto old_status = old_one.wait(10s);
  EXPECT_EQ(old_status, std::optional<int>(0)) << "the old locator did not exit by itself";
  std::this_thread::sleep_for(3s);
  const auto t_end = mono_now();
  EXPECT_EQ(rec.stop(), 0);
  if (new_pid > 0) {
    ::kill(new_pid, SIGTERM);
    for (int i = 0; i < 100 && ::kill(new_pid, 0) == 0; ++i) std::this_thread::sleep_for(50ms);
  }

  const auto all = read_arrivals(arrivals());
  std::map<std::pair<std::string, std::uint64_t>, int> windows;
  // From a second before the swap on (at start-up, before the stronger
  // writer's first sample, a subscriber may take one window from both).
  for (const auto& a : all)
    if (a.mono_ns >= t_swap - seconds(1)) ++windows[{a.tag, a.stamp_ns}];
  for (const auto& [key, n] : windows)
    EXPECT_EQ(n, 1) << key.first << " window " << key.second << " arrived " << n << " times";
  const auto tags = by_tag(all);
  ASSERT_EQ(tags.size(), tags_.size());
  for (const auto& [id, trace] : tags) {
    const double normal = largest_gap_s(trace, t_swap - seconds(2), t_swap);
    EXPECT_GT(normal, 0) << id;
    const double during = largest_gap_s(trace, t_swap, t_end);
    EXPECT_LE(during, normal + 0.1)
        << id << ": largest gap during the swap " << during << " s (normal " << normal << " s)";
    // Every window, one after the other, across the swap.
    std::uint64_t previous = 0;
    for (const auto& a : trace) {
      if (a.mono_ns < t_swap - seconds(1)) continue;
      if (previous) {
        EXPECT_EQ(a.stamp_ns - previous, 15'000'000'000ull) << id << " after window " << previous;
      }
      previous = a.stamp_ns;
    }
    EXPECT_EQ(locators_between(trace, t_swapped, t_end), std::set<std::string>{"loc-new"}) << id;
  }
}

// Bad requests are refused with a reason: the same id twice, a locator that
// does not run, and a swap to another shard (refused by the old locator).
TEST_F(SwapTest, SwapLocatorRefusesBadRequests) {
  auto swap = [&](std::vector<std::string> extra, const std::string& log) {
    std::vector<std::string> args{"swap-locator",    "--site",    site_,
                                  "--domain",        domain_,     "--qos-profiles",
                                  LANDMARC_QOS_FILE, "--timeout", "20"};
    args.insert(args.end(), extra.begin(), extra.end());
    const int rc = run(LANDMARC_CLI, args, dir_ / log, 60);
    std::ifstream f(dir_ / log);
    return std::make_pair(rc, std::string((std::istreambuf_iterator<char>(f)), {}));
  };
  auto [same_rc, same_out] = swap({"--old", "a", "--new", "a"}, "same.log");
  EXPECT_EQ(same_rc, 2) << same_out;
  EXPECT_NE(same_out.find("must differ"), std::string::npos) << same_out;

  auto [absent_rc, absent_out] = swap({"--old", "nobody", "--new", "b"}, "absent.log");
  EXPECT_EQ(absent_rc, 1) << absent_out;
  EXPECT_NE(absent_out.find("no locator 'nobody'"), std::string::npos) << absent_out;

  EXPECT_EQ(run(service("landmarc-locator"), {"--site", site_, "--id", "x", "--replace", "x"},
                dir_ / "self.log"),
            2);

  auto agg = aggregator();
  auto old_one = start("landmarc-locator", "loc-a", {});
  auto rec = recorder(600);
  std::this_thread::sleep_for(1500ms);
  auto gw = gateway();
  ASSERT_TRUE(wait_all_from("loc-a", 30s));
  auto [shard_rc, shard_out] = swap({"--old", "loc-a", "--new", "loc-b", "--shard", "1/2", "--log",
                                     (dir_ / "loc-b.log").string()},
                                    "shard.log");
  EXPECT_EQ(shard_rc, 1) << shard_out;
  EXPECT_NE(shard_out.find("exited with status 2"), std::string::npos) << shard_out;
  EXPECT_NE(shard_out.find("refused the swap"), std::string::npos) << shard_out;
  // The old one goes on publishing every tag.
  const auto t = mono_now();
  std::this_thread::sleep_for(1s);
  for (const auto& [id, trace] : by_tag(read_arrivals(arrivals())))
    EXPECT_EQ(locators_between(trace, t, mono_now()), std::set<std::string>{"loc-a"}) << id;
}

// --shard i/3 on three locators: each tag comes from exactly one of them,
// the one its FNV-1a hash names, and together they cover every tag.
TEST_F(SwapTest, ThreeShardsServeEveryTagExactlyOnce) {
  auto agg = aggregator();
  std::vector<Process> shards;
  for (int i = 0; i < 3; ++i)
    shards.push_back(
        start("landmarc-locator", fmt::format("shard-{}", i), {"--shard", fmt::format("{}/3", i)}));
  auto rec = recorder(8);
  std::this_thread::sleep_for(1500ms);
  auto gw = gateway();
  ASSERT_EQ(rec.wait(60s), std::optional<int>(0));

  // Each shard's failover reader heard its own writer only (shard
  // partitions), while the recorder, in the default partition, heard all.
  for (int i = 0; i < 3; ++i) {
    auto& shard = shards[static_cast<std::size_t>(i)];
    EXPECT_EQ(shard.stop(), 0) << shard.log();
    EXPECT_NE(
        shard.log().find(fmt::format("failover reader: 1 writer(s) of shard {}/3 matched", i)),
        std::string::npos)
        << shard.log();
  }
  const auto tags = by_tag(read_arrivals(arrivals()));
  std::set<std::string> seen;
  std::set<std::string> shards_used;
  for (const auto& [id, trace] : tags) {
    seen.insert(id);
    std::set<std::string> from;
    for (const auto& a : trace) from.insert(a.locator);
    const auto expected = fmt::format("shard-{}", locator_service::shard_hash(id) % 3);
    EXPECT_EQ(from, std::set<std::string>{expected}) << id;
    shards_used.insert(expected);
  }
  EXPECT_EQ(seen, tags_) << "the shards together must cover every tracking tag";
  // The testbed's 8 tags hash onto more than one shard, so the split is real.
  EXPECT_GE(shards_used.size(), 2u);
}

}  // namespace
}  // namespace landmarc::test
