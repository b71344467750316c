// Failover of the locators: the ledger that fills a lost owner's gap and the
// reclaim of a shard by a restarted or resumed locator, driven event by
// event with a hand-made clock: no DDS, no threads, no sleeps.

#include <gtest/gtest.h>
#include <CLI/CLI.hpp>

#include "landmarc/locator_service/failover_ledger.hpp"
#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/locator_service/swap_protocol.hpp"

namespace landmarc::locator_service {
namespace {

using namespace std::chrono_literals;
using swap::Clock;

const Clock::time_point t0 = Clock::time_point{} + 1000s;
const failover::WriterKey owner{1}, mine{2}, other{3};

using Ledger = failover::Ledger<std::string>;

std::vector<std::string> texts(const std::vector<Ledger::Kept>& kept) {
  std::vector<std::string> out;
  for (const auto& k : kept) out.push_back(k.estimate);
  return out;
}

// The owner published windows 1 and 2 of both tags, then died; we computed
// 1..4 and our 4 of tag a reached subscribers once they dropped the owner.
TEST(FailoverLedger, LostOwnerGapIsSentOnceAfterTheMarginOldestFirst) {
  Ledger ledger({10s, 250ms});
  for (std::uint64_t w = 1; w <= 4; ++w)
    for (const std::string tag : {"a", "b"})
      ledger.kept(tag, w, {7, w}, tag + std::to_string(w), t0 + w * 250ms);
  for (std::uint64_t w = 1; w <= 2; ++w)
    for (const std::string tag : {"a", "b"}) ledger.observed(tag, w, owner, t0 + w * 250ms);
  ledger.writer_lost(owner, t0 + 2s);
  ledger.observed("a", 4, mine, t0 + 2s + 100ms);
  EXPECT_TRUE(ledger.has_gaps());
  EXPECT_TRUE(ledger.due(t0 + 2s + 200ms).empty()) << "before the margin";
  EXPECT_TRUE(ledger.has_gaps());
  EXPECT_EQ(texts(ledger.due(t0 + 2s + 250ms)), (std::vector<std::string>{"a3", "b3", "b4"}));
  EXPECT_FALSE(ledger.has_gaps());
  EXPECT_TRUE(ledger.due(t0 + 5s).empty()) << "sent once";
}

// Losing a writer that owns nothing (a standby, or another shard's
// locator) sends nothing; nor does losing one whose tags we took already.
TEST(FailoverLedger, WriterThatOwnsNothingLeavesNoGap) {
  Ledger ledger({10s, 250ms});
  ledger.kept("a", 1, {7, 1}, "a1", t0);
  ledger.observed("a", 1, owner, t0);
  ledger.writer_lost(other, t0 + 1s);
  EXPECT_FALSE(ledger.has_gaps());
  ledger.kept("a", 2, {7, 2}, "a2", t0 + 1s);
  ledger.observed("a", 2, mine, t0 + 1s);
  ledger.writer_lost(owner, t0 + 2s);
  EXPECT_TRUE(ledger.due(t0 + 3s).empty());
}

// Estimates older than the keep window are gone: a gap is filled only
// from what is still kept.
TEST(FailoverLedger, OnlyRecentEstimatesAreKept) {
  Ledger ledger({1s, 250ms});
  ledger.kept("a", 1, {7, 1}, "a1", t0);
  ledger.kept("a", 2, {7, 2}, "a2", t0 + 900ms);
  ledger.observed("a", 0, owner, t0);
  ledger.kept("a", 3, {7, 3}, "a3", t0 + 1500ms);
  EXPECT_EQ(ledger.kept_count(), 2u);
  ledger.writer_lost(owner, t0 + 1500ms);
  EXPECT_EQ(texts(ledger.due(t0 + 1750ms)), (std::vector<std::string>{"a2", "a3"}));

  Ledger small({10s, 250ms, 2});
  for (std::uint64_t w = 1; w <= 5; ++w) small.kept("a", w, {7, w}, "a" + std::to_string(w), t0);
  EXPECT_EQ(small.kept_count(), 2u) << "bounded by count too";
}

// Two locators of one shard: the standby publishes, the owner restarts.
struct Restart {
  swap::Config owner_cfg{"loc-1", "", "0/1", 10, 10s, 1s};
  swap::Config standby_cfg{"loc-2", "", "0/1", 5, 10s, 1s};
  swap::State owner = swap::initial_state(owner_cfg);
  swap::State standby = swap::initial_state(standby_cfg);
};

bus::LocatorHandover wire(const swap::Config& from, const swap::State& s, const swap::Outgoing& m,
                          int matched = 0) {
  return swap::to_message(from, s, m, matched);
}

TEST(Reclaim, StartingAloneWatchesForTheDiscoveryTimeThenPublishes) {
  Restart r;
  EXPECT_EQ(r.owner.role, swap::Role::Joining);
  EXPECT_TRUE(r.owner.discovering);
  EXPECT_EQ(swap::on_sample(r.owner, {1, 1}).use, swap::SampleUse::Hold);
  auto s = swap::on_tick(r.owner, r.owner_cfg, {t0, 1, 0, false, {}, ""});
  EXPECT_TRUE(s.effects.send.empty());
  EXPECT_FALSE(s.effects.activate);
  s = swap::on_tick(s.state, r.owner_cfg, {t0 + 900ms, 1, 0, false, {}, ""});
  EXPECT_FALSE(s.effects.activate);
  s = swap::on_tick(s.state, r.owner_cfg, {t0 + 1100ms, 1, 0, false, {}, ""});
  EXPECT_TRUE(s.effects.activate);
  EXPECT_EQ(s.effects.create_writer, std::optional<int>(10));
  EXPECT_EQ(s.state.role, swap::Role::Active);
  EXPECT_FALSE(s.state.discovering);
  EXPECT_TRUE(s.effects.send.empty());
}

// The stronger owner restarts while the standby publishes: it asks, takes
// the shard at a boundary, and the standby goes back to reserve (it does
// not stop), publishing again after TAKEN (ignored by subscribers then).
TEST(Reclaim, StrongerRestartedOwnerTakesTheShardBackAndTheStandbyStays) {
  Restart r;
  r.standby.role = swap::Role::Active;
  r.standby.discovering = false;
  r.standby.has_writer = true;
  r.standby.strength = 5;
  auto o = swap::on_tick(r.owner, r.owner_cfg, {t0, 777, 0, false, {}, "loc-2"});
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.effects.send[0].kind, bus::HANDOVER_REQUEST);
  EXPECT_EQ(o.effects.send[0].to, "loc-2");
  EXPECT_EQ(o.effects.send[0].reason, swap::kReclaim);
  r.owner = o.state;
  auto s = swap::on_message(r.standby, r.standby_cfg, wire(r.owner_cfg, r.owner, o.effects.send[0]),
                            {t0, {42, 10 * 512}, 3, {}});
  ASSERT_EQ(s.effects.send.size(), 1u);
  EXPECT_EQ(s.effects.send[0].kind, bus::HANDOVER_OFFER);
  EXPECT_TRUE(s.state.reclaim);
  r.standby = s.state;
  o = swap::on_message(r.owner, r.owner_cfg, wire(r.standby_cfg, r.standby, s.effects.send[0], 3),
                       {t0, {42, 10 * 512}, 0, {}});
  EXPECT_EQ(o.effects.create_writer, std::optional<int>(10)) << "already the stronger";
  r.owner = o.state;
  o = swap::on_tick(r.owner, r.owner_cfg, {t0 + 100ms, 0, 3, false, {}, ""});
  r.owner = o.state;
  o = swap::on_tick(r.owner, r.owner_cfg, {t0 + 400ms, 0, 3, false, {}, ""});
  ASSERT_EQ(o.effects.send.size(), 1u);
  ASSERT_EQ(o.effects.send[0].kind, bus::HANDOVER_READY);
  r.owner = o.state;
  s = swap::on_message(r.standby, r.standby_cfg, wire(r.owner_cfg, r.owner, o.effects.send[0]),
                       {t0 + 410ms, {42, 11 * 512}, 3, {}, 10 * 512});
  ASSERT_EQ(s.effects.send.size(), 1u);
  EXPECT_EQ(s.effects.send[0].kind, bus::HANDOVER_YIELDED);
  r.standby = s.state;
  EXPECT_TRUE(swap::may_publish(r.standby, {42, 12 * 512}));
  EXPECT_FALSE(swap::may_publish(r.standby, {42, 13 * 512}));
  const std::vector<swap::SampleId> held{{42, 11 * 512}};
  o = swap::on_message(r.owner, r.owner_cfg, wire(r.standby_cfg, r.standby, s.effects.send[0]),
                       {t0 + 420ms, {42, 11 * 512}, 3, held});
  EXPECT_TRUE(o.effects.activate);
  r.owner = o.state;
  EXPECT_FALSE(swap::may_publish(r.owner, {42, 12 * 512}));
  EXPECT_TRUE(swap::may_publish(r.owner, {42, 13 * 512}));
  r.owner = swap::on_sample(r.owner, {42, 13 * 512}).state;
  ASSERT_TRUE(swap::wants_acknowledgment(r.owner, r.owner_cfg, t0 + 700ms, true));
  o = swap::on_tick(r.owner, r.owner_cfg, {t0 + 700ms, 0, 3, true, true, ""});
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.effects.send[0].kind, bus::HANDOVER_TAKEN);
  s = swap::on_message(r.standby, r.standby_cfg, wire(r.owner_cfg, o.state, o.effects.send[0]),
                       {t0 + 710ms, {42, 13 * 512}, 3, {}});
  EXPECT_FALSE(s.effects.stop) << "a reclaimed standby stays in reserve";
  EXPECT_EQ(s.state.role, swap::Role::Active);
  EXPECT_TRUE(s.state.peer.empty());
  EXPECT_TRUE(swap::may_publish(s.state, {42, 14 * 512}));
}

// Restarted weaker than the one that publishes: it stays in reserve,
// publishing at its own strength, and releases the other's offer.
TEST(Reclaim, WeakerRestartedLocatorStaysInReserve) {
  Restart r;
  r.owner_cfg.strength = 1;
  r.owner = swap::initial_state(r.owner_cfg);
  r.standby.role = swap::Role::Active;
  r.standby.discovering = false;
  r.standby.has_writer = true;
  r.standby.strength = 5;
  auto o = swap::on_tick(r.owner, r.owner_cfg, {t0, 777, 0, false, {}, "loc-2"});
  r.owner = o.state;
  auto s = swap::on_message(r.standby, r.standby_cfg, wire(r.owner_cfg, r.owner, o.effects.send[0]),
                            {t0, {42, 10 * 512}, 3, {}});
  r.standby = s.state;
  o = swap::on_message(r.owner, r.owner_cfg, wire(r.standby_cfg, r.standby, s.effects.send[0], 3),
                       {t0, {42, 10 * 512}, 0, {}});
  EXPECT_TRUE(o.effects.activate);
  EXPECT_EQ(o.effects.create_writer, std::optional<int>(1));
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.effects.send[0].kind, bus::HANDOVER_REFUSED);
  EXPECT_EQ(o.state.role, swap::Role::Active);
  s = swap::on_message(r.standby, r.standby_cfg, wire(r.owner_cfg, o.state, o.effects.send[0]),
                       {t0, {42, 10 * 512}, 3, {}});
  EXPECT_FALSE(s.state.offered);
  EXPECT_TRUE(s.state.peer.empty());
  EXPECT_FALSE(s.effects.stop);
  EXPECT_FALSE(s.effects.exit_code.has_value());
}

// Resumed after SIGSTOP: an active locator drops its writer and joins
// again; one in the middle of a swap, or started with --replace, does not.
TEST(Reclaim, ResumedActiveLocatorDropsItsWriterAndJoinsAgain) {
  Restart r;
  auto a = swap::on_tick(r.owner, r.owner_cfg, {t0, 1, 0, false, {}, ""});
  a = swap::on_tick(a.state, r.owner_cfg, {t0 + 2s, 1, 0, false, {}, ""});
  ASSERT_EQ(a.state.role, swap::Role::Active);
  auto resumed = swap::on_resumed(a.state, r.owner_cfg);
  EXPECT_TRUE(resumed.effects.drop_writer);
  EXPECT_EQ(resumed.state.role, swap::Role::Joining);
  EXPECT_TRUE(resumed.state.discovering);
  EXPECT_FALSE(resumed.state.has_writer);
  EXPECT_EQ(swap::on_sample(resumed.state, {1, 5}).use, swap::SampleUse::Hold);

  auto offered = a.state;
  offered.offered = true;
  EXPECT_FALSE(swap::on_resumed(offered, r.owner_cfg).effects.drop_writer);
  auto yielding = a.state;
  yielding.role = swap::Role::Yielding;
  EXPECT_EQ(swap::on_resumed(yielding, r.owner_cfg).state.role, swap::Role::Yielding);
  swap::Config replacing{"new", "old", "0/1", 0, 10s, 1s};
  auto joined = swap::initial_state(replacing);
  joined.role = swap::Role::Active;
  joined.has_writer = true;
  EXPECT_FALSE(swap::on_resumed(joined, replacing).effects.drop_writer);
}

// Every bad value of a numeric flag is refused at parsing with a message
// that names the value and the rule (not the largest double, 309 digits).
TEST(LocatorOptions, BadValuesGetShortMessagesNamingTheValue) {
  const std::vector<std::pair<std::string, std::string>> bad{{"--strength", "-1"},
                                                             {"--strength", "1.5"},
                                                             {"--wait-calibration", "-1"},
                                                             {"--wait-calibration", "nan"},
                                                             {"--lease", "0.1"},
                                                             {"--lease", "inf"},
                                                             {"--handover-timeout", "0"},
                                                             {"--threads", "5000"},
                                                             {"--k", "0"},
                                                             {"--shard", "2/1"},
                                                             {"--shard", "x"}};
  for (const auto& [flag, value] : bad) {
    CLI::App app;
    LocatorOptions o;
    add_locator_options(app, o);
    try {
      app.parse(std::vector<std::string>{value, flag});  // CLI11 parses back to front
      ADD_FAILURE() << "accepted " << flag << " " << value;
    } catch (const CLI::ParseError& e) {
      const std::string what = e.what();
      EXPECT_LT(what.size(), 100u) << what;
      EXPECT_NE(what.find(value), std::string::npos) << what;
      EXPECT_NE(what.find(flag), std::string::npos) << what;
    }
  }
  CLI::App app;
  LocatorOptions o;
  add_locator_options(app, o);
  app.parse(std::vector<std::string>{"1/3", "--shard", "0.3", "--lease", "2", "--strength"});
  EXPECT_EQ(o.strength, 2);
  EXPECT_EQ(o.lease_s, 0.3);
  EXPECT_EQ(o.shard, "1/3");
}

}  // namespace
}  // namespace landmarc::locator_service
