// The planned-swap state machine of two locators, driven event by event
// with a hand-made clock: no DDS, no threads, no sleeps.

#include <gtest/gtest.h>

#include <thread>

#include "landmarc/locator_service/swap_protocol.hpp"

namespace landmarc::locator_service::swap {
namespace {

using namespace std::chrono_literals;

const Clock::time_point t0 = Clock::time_point{} + 1000s;

bus::LocatorHandover wire(const Config& from, const State& s, const Outgoing& m,
                          int matched_readers = 0) {
  return to_message(from, s, m, matched_readers);
}

struct Pair {
  Config old_cfg{"old", "", "0/1", 5, 10s};
  Config new_cfg{"new", "old", "0/1", 0, 10s};
  State old_s = initial_state(old_cfg);
  State new_s = initial_state(new_cfg);
};

TEST(SwapProtocol, InitialRoles) {
  Pair p;
  EXPECT_EQ(p.old_s.role, Role::Active);
  EXPECT_TRUE(p.old_s.has_writer);
  EXPECT_EQ(p.old_s.strength, 5);
  EXPECT_EQ(p.new_s.role, Role::Joining);
  EXPECT_FALSE(p.new_s.has_writer);
  EXPECT_EQ(on_sample(p.new_s, {1, 1}).use, SampleUse::Hold);
  EXPECT_EQ(on_sample(p.old_s, {1, 1}).use, SampleUse::Locate);
}

// Tumbling samples are numbered by window (a step of many numbers between
// one window's sample and the next): the boundary still leaves the old one
// one whole sample, so YIELDED has an update interval to arrive.
TEST(SwapProtocol, WindowNumberedSamplesKeepOneSampleOfLead) {
  Pair p;
  auto n = on_tick(p.new_s, p.new_cfg, {t0, 777, 0, false, {}});
  p.new_s = n.state;
  auto o = on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, n.effects.send[0]),
                      {t0, {42, 10 * 512}, 3, {}});
  p.old_s = o.state;
  n = on_message(p.new_s, p.new_cfg, wire(p.old_cfg, p.old_s, o.effects.send[0], 3),
                 {t0, {42, 10 * 512}, 0, {}});
  p.new_s = n.state;
  n = on_tick(p.new_s, p.new_cfg, {t0 + 200ms, 0, 3, false, {}});
  p.new_s = n.state;
  n = on_tick(p.new_s, p.new_cfg, {t0 + 450ms, 0, 3, false, {}});
  ASSERT_EQ(n.effects.send.size(), 1u);
  ASSERT_EQ(n.effects.send[0].kind, bus::HANDOVER_READY);
  p.new_s = n.state;
  // Window 17's sample was the newest, window 16's the one before.
  o = on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, n.effects.send[0]),
                 {t0 + 460ms, {42, 17 * 512}, 3, {}, 16 * 512});
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.state.role, Role::Yielding);
  // Window 18 is still the old one's, window 19 the new one's.
  EXPECT_EQ(o.state.boundary.sequence, 19u * 512);
  EXPECT_TRUE(may_publish(o.state, {42, 18 * 512}));
  EXPECT_FALSE(may_publish(o.state, {42, 19 * 512}));
}

TEST(SwapProtocol, FullSwapPublishesEverySampleExactlyOnce) {
  Pair p;
  // The new one asks.
  auto n = on_tick(p.new_s, p.new_cfg, {t0, 777, 0, false, {}});
  ASSERT_EQ(n.effects.send.size(), 1u);
  EXPECT_EQ(n.effects.send[0].kind, bus::HANDOVER_REQUEST);
  EXPECT_EQ(n.effects.send[0].to, "old");
  p.new_s = n.state;
  EXPECT_EQ(p.new_s.session, 777u);
  // The old one offers its strength and its 3 subscribers.
  auto o = on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, n.effects.send[0]),
                      {t0, {42, 10}, 3, {}});
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.effects.send[0].kind, bus::HANDOVER_OFFER);
  p.old_s = o.state;
  EXPECT_TRUE(p.old_s.offered);
  EXPECT_EQ(p.old_s.peer, "new");
  // The new one creates a stronger writer.
  n = on_message(p.new_s, p.new_cfg, wire(p.old_cfg, p.old_s, o.effects.send[0], 3),
                 {t0, {42, 10}, 0, {}});
  ASSERT_TRUE(n.effects.create_writer);
  EXPECT_EQ(*n.effects.create_writer, 6);
  p.new_s = n.state;
  EXPECT_EQ(p.new_s.peer_matched_readers, 3);
  // Only 2 of 3 subscribers matched: no READY yet.
  n = on_tick(p.new_s, p.new_cfg, {t0 + 100ms, 0, 2, false, {}});
  EXPECT_TRUE(n.effects.send.empty());
  p.new_s = n.state;
  // All 3: READY once they had 200 ms to settle.
  n = on_tick(p.new_s, p.new_cfg, {t0 + 200ms, 0, 3, false, {}});
  EXPECT_TRUE(n.effects.send.empty());
  p.new_s = n.state;
  n = on_tick(p.new_s, p.new_cfg, {t0 + 450ms, 0, 3, false, {}});
  ASSERT_EQ(n.effects.send.size(), 1u);
  EXPECT_EQ(n.effects.send[0].kind, bus::HANDOVER_READY);
  p.new_s = n.state;
  // The old one yields from the sample after next.
  o = on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, n.effects.send[0]),
                 {t0 + 460ms, {42, 17}, 3, {}});
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.effects.send[0].kind, bus::HANDOVER_YIELDED);
  p.old_s = o.state;
  EXPECT_EQ(p.old_s.role, Role::Yielding);
  EXPECT_EQ(p.old_s.boundary.sequence, 19u);
  // The new one held 16..18 of run 42: 16..18 are the old one's.
  const std::vector<SampleId> held{{42, 16}, {42, 17}, {42, 18}};
  n = on_message(p.new_s, p.new_cfg, wire(p.old_cfg, p.old_s, o.effects.send[0]),
                 {t0 + 470ms, {42, 18}, 3, held});
  EXPECT_TRUE(n.effects.activate);
  EXPECT_FALSE(n.effects.create_writer);  // it exists already
  p.new_s = n.state;
  EXPECT_EQ(p.new_s.role, Role::Active);
  EXPECT_TRUE(p.new_s.taking_over);
  EXPECT_TRUE(p.new_s.awaiting_own_sample);  // nothing held was its own
  // Exactly one of the two publishes each sample, on both sides of the boundary.
  for (std::uint64_t seq = 10; seq < 30; ++seq) {
    EXPECT_NE(may_publish(p.old_s, {42, seq}), may_publish(p.new_s, {42, seq})) << seq;
    EXPECT_EQ(may_publish(p.new_s, {42, seq}), seq >= 19) << seq;
  }
  // Sample 19 is the new one's first: its tags become the expected ones.
  auto first = on_sample(p.new_s, {42, 19});
  EXPECT_EQ(first.use, SampleUse::ExpectAndLocate);
  p.new_s = first.state;
  EXPECT_EQ(on_sample(p.new_s, {42, 20}).use, SampleUse::Locate);
  // Published but not acknowledged: the old one stays.
  EXPECT_TRUE(wants_acknowledgment(p.new_s, p.new_cfg, t0 + 500ms, true));
  EXPECT_FALSE(wants_acknowledgment(p.new_s, p.new_cfg, t0 + 500ms, false));
  n = on_tick(p.new_s, p.new_cfg, {t0 + 500ms, 0, 3, true, false});
  EXPECT_TRUE(n.effects.send.empty());
  p.new_s = n.state;
  // Acknowledged: TAKEN, and the old one stops.
  n = on_tick(p.new_s, p.new_cfg, {t0 + 550ms, 0, 3, true, true});
  ASSERT_EQ(n.effects.send.size(), 1u);
  EXPECT_EQ(n.effects.send[0].kind, bus::HANDOVER_TAKEN);
  p.new_s = n.state;
  EXPECT_FALSE(p.new_s.taking_over);
  o = on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, n.effects.send[0]),
                 {t0 + 560ms, {42, 21}, 3, {}});
  EXPECT_TRUE(o.effects.stop);
  EXPECT_FALSE(o.effects.exit_code);
}

TEST(SwapProtocol, OtherShardIsRefusedAndTheNewOneExitsWithUsage) {
  Pair p;
  p.new_cfg.shard = "1/2";
  auto n = on_tick(p.new_s, p.new_cfg, {t0, 9, 0, false, {}});
  p.new_s = n.state;
  auto o = on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, n.effects.send[0]),
                      {t0, {1, 1}, 0, {}});
  ASSERT_EQ(o.effects.send.size(), 1u);
  EXPECT_EQ(o.effects.send[0].kind, bus::HANDOVER_REFUSED);
  EXPECT_NE(o.effects.send[0].reason.find("1/2"), std::string::npos);
  EXPECT_EQ(o.state.role, Role::Active);
  EXPECT_TRUE(o.state.peer.empty());
  n = on_message(p.new_s, p.new_cfg, wire(p.old_cfg, o.state, o.effects.send[0]),
                 {t0, {1, 1}, 0, {}});
  EXPECT_TRUE(n.effects.stop);
  ASSERT_TRUE(n.effects.exit_code);
  EXPECT_EQ(*n.effects.exit_code, 2);
}

TEST(SwapProtocol, MessagesForOthersOrOfAnotherSessionChangeNothing) {
  Pair p;
  p.new_s = on_tick(p.new_s, p.new_cfg, {t0, 5, 0, false, {}}).state;
  bus::LocatorHandover offer = wire(p.old_cfg, p.old_s, {"new", bus::HANDOVER_OFFER, {}});
  offer.session(4);  // an earlier swap's
  auto n = on_message(p.new_s, p.new_cfg, offer, {t0, {}, 0, {}});
  EXPECT_FALSE(n.effects.create_writer);
  offer.session(5);
  offer.receiver("someone-else");
  n = on_message(p.new_s, p.new_cfg, offer, {t0, {}, 0, {}});
  EXPECT_FALSE(n.effects.create_writer);
  // A second REQUEST from a third locator while one is in progress.
  auto o =
      on_message(p.old_s, p.old_cfg, wire(p.new_cfg, p.new_s, {"old", bus::HANDOVER_REQUEST, {}}),
                 {t0, {}, 0, {}});
  p.old_s = o.state;
  Config third{"third", "old", "0/1", 0, 10s};
  State third_s = initial_state(third);
  third_s.session = 99;
  o = on_message(p.old_s, p.old_cfg, wire(third, third_s, {"old", bus::HANDOVER_REQUEST, {}}),
                 {t0, {}, 0, {}});
  EXPECT_TRUE(o.effects.send.empty());
  EXPECT_EQ(o.state.peer, "new");
  ASSERT_EQ(o.effects.notes.size(), 1u);
  EXPECT_EQ(o.effects.notes[0].level, Level::Warn);
}

TEST(SwapProtocol, JoiningWithoutAnswerActivatesAtItsOwnStrength) {
  Pair p;
  p.new_cfg.strength = 3;
  p.new_s = on_tick(p.new_s, p.new_cfg, {t0, 1, 0, false, {}}).state;
  auto n = on_tick(p.new_s, p.new_cfg, {t0 + 9s, 0, 0, false, {}});
  EXPECT_FALSE(n.effects.activate);
  n = on_tick(n.state, p.new_cfg, {t0 + 11s, 0, 0, false, {}});
  EXPECT_TRUE(n.effects.activate);
  ASSERT_TRUE(n.effects.create_writer);
  EXPECT_EQ(*n.effects.create_writer, 3);
  EXPECT_EQ(n.state.role, Role::Active);
  EXPECT_EQ(on_sample(n.state, {1, 1}).use, SampleUse::Locate);
}

TEST(SwapProtocol, UnmatchedSubscribersDelayReadyOnlyHalfATimeout) {
  Pair p;
  p.new_s.session = 1;
  p.new_s.has_writer = true;
  p.new_s.peer_matched_readers = 2;
  p.new_s.step_since = t0;
  auto n = on_tick(p.new_s, p.new_cfg, {t0 + 4s, 0, 1, false, {}});
  EXPECT_TRUE(n.effects.send.empty());
  n = on_tick(n.state, p.new_cfg, {t0 + 5s + 1ms, 0, 1, false, {}});
  ASSERT_EQ(n.effects.send.size(), 1u);
  EXPECT_EQ(n.effects.send[0].kind, bus::HANDOVER_READY);
  ASSERT_FALSE(n.effects.notes.empty());
  EXPECT_EQ(n.effects.notes[0].level, Level::Warn);
}

// READY waits for a calibration as well as for the subscribers (200 ms
// after both), and goes anyway, with a warning, after half a timeout.
TEST(SwapProtocol, ReadyWaitsForACalibrationOnlyHalfATimeout) {
  Pair p;
  p.new_s.session = 1;
  p.new_s.has_writer = true;
  p.new_s.peer_matched_readers = 1;
  p.new_s.step_since = t0;
  TickContext c{t0 + 1s, 0, 1, false, {}};
  c.calibrated = false;
  auto n = on_tick(p.new_s, p.new_cfg, c);
  EXPECT_TRUE(n.effects.send.empty());
  c.now = t0 + 2s;
  n = on_tick(n.state, p.new_cfg, c);
  EXPECT_TRUE(n.effects.send.empty()) << "READY before a calibration arrived";
  c.calibrated = true;
  c.now = t0 + 2100ms;
  n = on_tick(n.state, p.new_cfg, c);
  EXPECT_TRUE(n.effects.send.empty()) << "READY without 200 ms to settle";
  c.now = t0 + 2301ms;
  n = on_tick(n.state, p.new_cfg, c);
  ASSERT_EQ(n.effects.send.size(), 1u);
  EXPECT_EQ(n.effects.send[0].kind, bus::HANDOVER_READY);
  EXPECT_TRUE(n.effects.notes.empty());

  c.calibrated = false;  // never calibrated: half a timeout, then anyway
  c.now = t0 + 5s + 1ms;
  auto late = on_tick(p.new_s, p.new_cfg, c);
  ASSERT_EQ(late.effects.send.size(), 1u);
  EXPECT_EQ(late.effects.send[0].kind, bus::HANDOVER_READY);
  ASSERT_EQ(late.effects.notes.size(), 1u);
  EXPECT_NE(late.effects.notes[0].text.find("no calibration"), std::string::npos);
}

TEST(SwapProtocol, YieldingWithoutTakeoverPublishesAgain) {
  Pair p;
  p.old_s.role = Role::Yielding;
  p.old_s.peer = "new";
  p.old_s.has_boundary = true;
  p.old_s.boundary = {7, 20};
  p.old_s.step_since = t0;
  EXPECT_FALSE(may_publish(p.old_s, {7, 20}));
  auto o = on_tick(p.old_s, p.old_cfg, {t0 + 10s + 1ms, 0, 0, false, {}});
  EXPECT_EQ(o.state.role, Role::Active);
  EXPECT_TRUE(may_publish(o.state, {7, 20}));
  EXPECT_TRUE(o.state.peer.empty());
}

TEST(SwapProtocol, TakeoverReleasesTheOldOneWhenLateEvenUnacknowledged) {
  Pair p;
  p.new_s.role = Role::Active;
  p.new_s.taking_over = true;
  p.new_s.step_since = t0;
  auto n = on_tick(p.new_s, p.new_cfg, {t0 + 1s, 0, 1, false, {}});
  EXPECT_TRUE(n.effects.send.empty());
  EXPECT_TRUE(wants_acknowledgment(p.new_s, p.new_cfg, t0 + 6s, false));
  n = on_tick(p.new_s, p.new_cfg, {t0 + 6s, 0, 1, false, false});
  ASSERT_EQ(n.effects.send.size(), 1u);
  EXPECT_EQ(n.effects.send[0].kind, bus::HANDOVER_TAKEN);
  EXPECT_FALSE(n.state.taking_over);
}

TEST(SwapProtocol, SamplesSkippedWhileJoiningAreReportedAsLost) {
  Pair p;
  p.new_s.session = 3;
  p.new_s.ready_sent = true;
  bus::LocatorHandover y = wire(p.old_cfg, p.old_s, {"new", bus::HANDOVER_YIELDED, {}});
  y.session(3);
  y.incarnation(8);
  y.from_sequence(10);
  const std::vector<SampleId> held{{8, 12}, {8, 13}};  // 10 and 11 never arrived
  auto n = on_message(p.new_s, p.new_cfg, y, {t0, {8, 13}, 0, held});
  EXPECT_TRUE(n.effects.activate);
  EXPECT_FALSE(n.state.awaiting_own_sample);  // 12 and 13 are its own
  ASSERT_FALSE(n.effects.notes.empty());
  EXPECT_EQ(n.effects.notes[0].level, Level::Error);
}

// The role the HTTP thread reads while the worker swaps it.
TEST(SwapProtocol, SharedRoleIsReadWhileWritten) {
  SharedRole role;
  std::atomic<bool> done{false};
  std::thread reader([&] {
    while (!done) {
      const Role r = role.get();
      ASSERT_TRUE(r == Role::Active || r == Role::Joining || r == Role::Yielding);
    }
  });
  for (int i = 0; i < 10000; ++i) role.set(i % 2 ? Role::Joining : Role::Active);
  done = true;
  reader.join();
  EXPECT_EQ(role.get(), Role::Joining);
}

}  // namespace
}  // namespace landmarc::locator_service::swap
