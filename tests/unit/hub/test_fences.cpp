// Fence engine: hysteresis, delays, dwell, zone changes, z range, and the
// spatial index against one engine per zone.

#include <gtest/gtest.h>

#include <algorithm>
#include <random>
#include <stdexcept>
#include <tuple>

#include "landmarc/hub/fences.hpp"

namespace landmarc::hub {
namespace {

constexpr std::int64_t kSecond = 1'000'000'000;
using Kind = FenceEventRecord::Kind;

Zone square(const std::string& id, double tolerance = 1.0) {
  Zone z;
  z.id = id;
  z.polygon = {{0, 0}, {10, 0}, {10, 10}, {0, 10}};
  z.tolerance_m = tolerance;
  return z;
}

LocationRecord fix(const std::string& tag, double x, double y, double t_s, double z = 0.0) {
  LocationRecord r;
  r.tag_id = tag;
  r.x = x;
  r.y = y;
  r.z = z;
  r.event_ns = static_cast<std::int64_t>(t_s * 1e9);
  return r;
}

std::vector<FenceEventRecord> feed(FenceEngine& engine, const std::vector<LocationRecord>& fixes) {
  std::vector<FenceEventRecord> all;
  for (const auto& f : fixes) {
    auto ev = engine.update(f);
    all.insert(all.end(), ev.begin(), ev.end());
  }
  return all;
}

// The events of `stream` decided by each next fix, and by the clock just
// before each fix (expire) and then the fix: a replay and the live run.
std::pair<std::vector<FenceEventRecord>, std::vector<FenceEventRecord>> by_fix_and_by_clock(
    const Zone& z, const std::vector<LocationRecord>& stream) {
  FenceEngine by_fix, by_clock;
  by_fix.set_zones({z});
  by_clock.set_zones({z});
  std::vector<FenceEventRecord> a, b;
  for (const auto& f : stream) {
    auto e = by_fix.update(f);
    a.insert(a.end(), e.begin(), e.end());
    auto due = by_clock.expire(f.event_ns - 1);
    b.insert(b.end(), due.begin(), due.end());
    e = by_clock.update(f);
    b.insert(b.end(), e.begin(), e.end());
  }
  return {a, b};
}

void expect_same_events(const std::vector<FenceEventRecord>& a,
                        const std::vector<FenceEventRecord>& b) {
  ASSERT_EQ(b.size(), a.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(std::tie(a[i].zone_id, a[i].tag_id, a[i].kind, a[i].event_ns, a[i].x),
              std::tie(b[i].zone_id, b[i].tag_id, b[i].kind, b[i].event_ns, b[i].x));
  }
}

TEST(FenceEngine, WalkThroughGivesExactlyOneEntryAndOneExit) {
  FenceEngine engine;
  engine.set_zones({square("room")});
  std::vector<LocationRecord> walk;
  for (int i = 0; i <= 80; ++i) walk.push_back(fix("t1", -5.0 + 0.25 * i, 5.0, i));
  const auto events = feed(engine, walk);
  ASSERT_EQ(events.size(), 2u);
  EXPECT_EQ(events[0].kind, Kind::Entry);
  EXPECT_DOUBLE_EQ(events[0].x, 1.25);  // first fix inside by more than 1 m
  EXPECT_EQ(events[0].event_ns, 25 * kSecond);
  EXPECT_EQ(events[1].kind, Kind::Exit);
  EXPECT_DOUBLE_EQ(events[1].x, 11.25);  // first fix outside by more than 1 m
  EXPECT_EQ(events[1].event_ns, 65 * kSecond);
  EXPECT_EQ(events[1].zone_id, "room");
  EXPECT_EQ(events[1].tag_id, "t1");
  EXPECT_TRUE(engine.inside("t1").empty());
}

TEST(FenceEngine, JitterOnTheBorderWithinToleranceGivesNothingAfterTheFirstDecision) {
  FenceEngine engine;
  engine.set_zones({square("room")});
  ASSERT_EQ(engine.update(fix("t1", 5, 5, 0)).size(), 1u);  // inside: the first decision
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> jitter(-0.99, 0.99);
  std::vector<LocationRecord> parked;
  for (int i = 1; i <= 2000; ++i) parked.push_back(fix("t1", 10.0 + jitter(rng), 5, i));
  EXPECT_TRUE(feed(engine, parked).empty());
  EXPECT_EQ(engine.inside("t1"), std::vector<std::string>{"room"});
  // A tag that starts on the border is never decided inside.
  std::vector<LocationRecord> outside_first;
  for (int i = 0; i <= 2000; ++i) outside_first.push_back(fix("t2", 10.0 + jitter(rng), 5, i));
  EXPECT_TRUE(feed(engine, outside_first).empty());
  EXPECT_TRUE(engine.inside("t2").empty());
  EXPECT_TRUE(engine.expire(1'000'000 * kSecond).empty());
}

TEST(FenceEngine, ExitWaitsForTheDelayAndABriefExcursionGivesNone) {
  Zone z = square("room");
  z.exit_delay_s = 5;
  FenceEngine engine;
  engine.set_zones({z});
  ASSERT_EQ(engine.update(fix("t1", 5, 5, 0)).size(), 1u);
  // Out at 10 s, back inside at 14 s: no exit.
  EXPECT_TRUE(engine.update(fix("t1", 15, 5, 10)).empty());
  EXPECT_TRUE(engine.update(fix("t1", 5, 5, 14)).empty());
  EXPECT_TRUE(engine.expire(30 * kSecond).empty());
  // Out at 20 s and staying out: the exit falls due at 25 s.
  EXPECT_TRUE(engine.update(fix("t1", 15, 5, 20)).empty());
  EXPECT_TRUE(engine.update(fix("t1", 16, 5, 24.9)).empty());
  const auto ev = engine.update(fix("t1", 17, 5, 25));
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, Kind::Exit);
  EXPECT_EQ(ev[0].event_ns, 25 * kSecond);
  EXPECT_DOUBLE_EQ(ev[0].x, 15);  // where it left
}

TEST(FenceEngine, ATagSilentInsideForTheTimeoutHasLeftWhereItWasLastSeen) {
  Zone z = square("room");
  z.timeout_s = 30;
  FenceEngine engine;
  engine.set_zones({z});
  ASSERT_EQ(engine.update(fix("t1", 5, 5, 0)).size(), 1u);
  // Fixes every 20 s keep it inside: no exit however long it stays.
  for (int i = 1; i <= 10; ++i) {
    EXPECT_TRUE(engine.expire(i * 20 * kSecond - 1).empty()) << i;
    EXPECT_TRUE(engine.update(fix("t1", 5, 4 + 0.1 * i, i * 20)).empty()) << i;
  }
  // Silent after 200 s: the exit falls due at 230 s, at the last fix's spot.
  EXPECT_TRUE(engine.expire(230 * kSecond - 1).empty());
  const auto ev = engine.expire(230 * kSecond);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, Kind::Exit);
  EXPECT_EQ(ev[0].event_ns, 230 * kSecond);
  EXPECT_DOUBLE_EQ(ev[0].y, 5.0);
  EXPECT_TRUE(engine.inside("t1").empty());
  EXPECT_TRUE(engine.expire(10'000 * kSecond).empty());  // once
  // Heard again inside: a new entry.
  const auto back = engine.update(fix("t1", 5, 5, 400));
  ASSERT_EQ(back.size(), 1u);
  EXPECT_EQ(back[0].kind, Kind::Entry);
}

TEST(FenceEngine, ATimeoutDecidedByTheNextFixEqualsTheClocks) {
  Zone z = square("room");
  z.timeout_s = 30;
  // In at 0 s, silent until 100 s, then heard inside again.
  const std::vector<LocationRecord> stream = {fix("t1", 5, 5, 0), fix("t1", 6, 5, 10),
                                              fix("t1", 5, 5, 100)};
  const auto [a, b] = by_fix_and_by_clock(z, stream);
  ASSERT_EQ(a.size(), 3u);  // entry, exit at 10 + 30 s, entry at 100 s
  EXPECT_EQ(a[1].kind, Kind::Exit);
  EXPECT_EQ(a[1].event_ns, 40 * kSecond);
  EXPECT_DOUBLE_EQ(a[1].x, 6);
  EXPECT_EQ(a[2].kind, Kind::Entry);
  expect_same_events(a, b);
}

TEST(FenceEngine, TheEarlierOfTheExitDelayAndTheTimeoutDecides) {
  Zone z = square("room");
  z.exit_delay_s = 10;
  z.timeout_s = 3;
  // In at 0 s, out at 2 s and silent: the timeout falls due at 5 s, before
  // the exit delay (12 s), whether the clock or the next fix decides it.
  const auto [a, b] =
      by_fix_and_by_clock(z, {fix("t1", 5, 5, 0), fix("t1", 15, 5, 2), fix("t1", 15, 5, 20)});
  ASSERT_EQ(a.size(), 2u);
  EXPECT_EQ(a[1].kind, Kind::Exit);
  EXPECT_EQ(a[1].event_ns, 5 * kSecond);
  expect_same_events(a, b);
  // With the delay the shorter, it decides.
  z.exit_delay_s = 1;
  const auto [c, d] =
      by_fix_and_by_clock(z, {fix("t1", 5, 5, 0), fix("t1", 15, 5, 2), fix("t1", 15, 5, 20)});
  ASSERT_EQ(c.size(), 2u);
  EXPECT_EQ(c[1].event_ns, 3 * kSecond);
  expect_same_events(c, d);
}

TEST(FenceEngine, AStayEndedAndBegunAtOneInstantLeavesOneTimeoutQueued) {
  Zone z = square("room", 0.5);
  z.timeout_s = 30;
  FenceEngine engine;
  engine.set_zones({z});
  // In, out (no delay) and in again, all at one instant, then silent.
  ASSERT_EQ(engine.update(fix("t1", 5, 5, 0)).size(), 1u);
  ASSERT_EQ(engine.update(fix("t1", 15, 5, 0)).size(), 1u);
  ASSERT_EQ(engine.update(fix("t1", 5, 5, 0)).size(), 1u);
  const auto ev = engine.expire(30 * kSecond);
  ASSERT_EQ(ev.size(), 1u);  // the second stay's timeout, once
  EXPECT_EQ(ev[0].kind, Kind::Exit);
  EXPECT_TRUE(engine.expire(1'000'000 * kSecond).empty());
}

TEST(FenceEngine, AZoneOnAnotherFloorContainsNoneOfTheFixes) {
  Zone upstairs = square("upstairs");
  upstairs.floor = 1;
  Zone here = square("here");
  here.floor = 0;
  Zone any = square("any");  // no floor: every fix may be in it
  FenceEngine engine(0);
  engine.set_zones({upstairs, here, any});
  const auto ev = engine.update(fix("t1", 5, 5, 0));
  ASSERT_EQ(ev.size(), 2u);
  EXPECT_EQ(ev[0].zone_id, "any");
  EXPECT_EQ(ev[1].zone_id, "here");
  EXPECT_EQ(engine.inside("t1"), (std::vector<std::string>{"any", "here"}));
  // Without a floor for the fixes, a zone's floor is not checked.
  FenceEngine unfloored;
  unfloored.set_zones({upstairs});
  EXPECT_EQ(unfloored.update(fix("t1", 5, 5, 0)).size(), 1u);
}

TEST(FenceEngine, ExpireGivesTheSameExitAsTheNextFixWould) {
  Zone z = square("room");
  z.exit_delay_s = 5;
  const std::vector<LocationRecord> stream = {fix("t1", 5, 5, 0), fix("t1", 15, 5, 10),
                                              fix("t1", 5, 5, 30)};
  const auto [a, b] = by_fix_and_by_clock(z, stream);
  ASSERT_EQ(a.size(), 3u);  // entry, exit due at 15 s, entry at 30 s
  EXPECT_EQ(a[1].kind, Kind::Exit);
  EXPECT_EQ(a[1].event_ns, 15 * kSecond);
  expect_same_events(a, b);
}

TEST(FenceEngine, ExpireEmitsDueExitsOnceWithoutNewFixes) {
  Zone z = square("room");
  z.exit_delay_s = 5;
  FenceEngine engine;
  engine.set_zones({z});
  engine.update(fix("t1", 5, 5, 0));
  engine.update(fix("t2", 5, 5, 0));
  engine.update(fix("t1", 20, 5, 10));
  engine.update(fix("t2", 20, 5, 11));
  EXPECT_TRUE(engine.expire(14 * kSecond).empty());
  auto due = engine.expire(15 * kSecond);
  ASSERT_EQ(due.size(), 1u);
  EXPECT_EQ(due[0].tag_id, "t1");
  EXPECT_EQ(due[0].event_ns, 15 * kSecond);
  due = engine.expire(100 * kSecond);
  ASSERT_EQ(due.size(), 1u);
  EXPECT_EQ(due[0].tag_id, "t2");
  EXPECT_EQ(due[0].event_ns, 16 * kSecond);
  EXPECT_TRUE(engine.expire(200 * kSecond).empty());
  EXPECT_TRUE(engine.inside("t1").empty());
}

TEST(FenceEngine, MinimumDwellDelaysTheEntryAndAShortVisitGivesNothing) {
  Zone z = square("room");
  z.min_dwell_s = 3;
  FenceEngine engine;
  engine.set_zones({z});
  EXPECT_TRUE(engine.update(fix("t1", 5, 5, 0)).empty());
  EXPECT_TRUE(engine.update(fix("t1", 5, 5, 2)).empty());
  const auto ev = engine.update(fix("t1", 5, 6, 3));
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, Kind::Entry);
  EXPECT_EQ(ev[0].event_ns, 3 * kSecond);
  // A short visit: in for 2 s, then out.
  EXPECT_TRUE(feed(engine, {fix("t2", 5, 5, 0), fix("t2", 5, 5, 2), fix("t2", 20, 5, 2.5),
                            fix("t2", 5, 5, 4), fix("t2", 5, 5, 6.9)})
                  .empty());
  EXPECT_EQ(engine.update(fix("t2", 5, 5, 7)).size(), 1u);  // 3 s since re-entering at 4 s
}

TEST(FenceEngine, SetZonesKeepsMembershipOfUnchangedZonesOnly) {
  Zone a = square("a"), b = square("b");
  b.revision = 1;
  FenceEngine engine;
  engine.set_zones({a, b});
  EXPECT_EQ(engine.update(fix("t1", 5, 5, 0)).size(), 2u);
  b.revision = 2;  // changed
  Zone c = square("c");
  engine.set_zones({c, b, a});
  EXPECT_EQ(engine.inside("t1"), std::vector<std::string>{"a"});
  const auto ev = engine.update(fix("t1", 5, 5, 1));
  ASSERT_EQ(ev.size(), 2u);  // b and c entered anew, a kept
  EXPECT_EQ(ev[0].zone_id, "b");
  EXPECT_EQ(ev[1].zone_id, "c");
  EXPECT_EQ(engine.inside("t1"), (std::vector<std::string>{"a", "b", "c"}));
  engine.set_zones({c});
  EXPECT_EQ(engine.inside("t1"), std::vector<std::string>{"c"});
  EXPECT_EQ(engine.zones().size(), 1u);
}

TEST(FenceEngine, RejectsInvalidOrDuplicateZonesAndKeepsItsState) {
  FenceEngine engine;
  engine.set_zones({square("a")});
  engine.update(fix("t1", 5, 5, 0));
  Zone bad = square("b");
  bad.polygon.pop_back();
  bad.polygon.pop_back();
  EXPECT_THROW(engine.set_zones({square("a"), bad}), std::invalid_argument);
  EXPECT_THROW(engine.set_zones({square("a"), square("a")}), std::invalid_argument);
  EXPECT_EQ(engine.zones().size(), 1u);
  EXPECT_EQ(engine.inside("t1"), std::vector<std::string>{"a"});
}

TEST(FenceEngine, ZRangeBoundsTheZoneWithTheSameTolerance) {
  Zone z = square("shelf", 0.5);
  z.z_min = 0;
  z.z_max = 3;
  FenceEngine engine;
  engine.set_zones({z});
  EXPECT_TRUE(engine.update(fix("t1", 5, 5, 0, 5.0)).empty());  // above it
  EXPECT_EQ(engine.update(fix("t1", 5, 5, 1, 1.5)).size(), 1u);
  EXPECT_TRUE(engine.update(fix("t1", 5, 5, 2, 3.4)).empty());  // within tolerance above
  const auto ev = engine.update(fix("t1", 5, 5, 3, 4.0));
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_EQ(ev[0].kind, Kind::Exit);
}

TEST(FenceEngine, CirclesAndOutOfOrderOrNonFiniteFixes) {
  Zone c;
  c.id = "dock";
  c.shape = Zone::Shape::Circle;
  c.center = {0, 0};
  c.radius_m = 5;
  c.tolerance_m = 0.5;
  FenceEngine engine;
  engine.set_zones({c});
  EXPECT_TRUE(engine.update(fix("t1", 4.6, 0, 0)).empty());  // within tolerance
  EXPECT_EQ(engine.update(fix("t1", 3, 3, 1)).size(), 1u);
  EXPECT_TRUE(engine.update(fix("t1", 9, 0, 0.5)).empty());  // older than the last fix: ignored
  EXPECT_TRUE(engine.update(fix("t1", NAN, 0, 2)).empty());
  EXPECT_EQ(engine.inside("t1"), std::vector<std::string>{"dock"});
  EXPECT_EQ(engine.update(fix("t1", 9, 0, 3)).size(), 1u);
}

// The grid must find exactly what checking every zone finds.
TEST(FenceEngine, SpatialIndexAgreesWithOneEnginePerZone) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<double> pos(0, 200), size(1, 12), tol(0, 1.5);
  std::vector<Zone> zones;
  for (int i = 0; i < 300; ++i) {
    Zone z;
    z.id = "z" + std::to_string(i);
    const double x = pos(rng), y = pos(rng), w = size(rng), h = size(rng);
    if (i % 3 == 0) {
      z.shape = Zone::Shape::Circle;
      z.center = {x, y};
      z.radius_m = w / 2;
    } else {
      z.polygon = {{x, y}, {x + w, y}, {x + w / 2, y + h / 3}, {x + w, y + h}, {x, y + h}};
    }
    z.tolerance_m = tol(rng);
    z.exit_delay_s = i % 2;
    zones.push_back(z);
  }
  FenceEngine indexed;
  indexed.set_zones(zones);
  std::vector<FenceEngine> single(zones.size());
  for (std::size_t i = 0; i < zones.size(); ++i) single[i].set_zones({zones[i]});

  std::vector<FenceEventRecord> got, want;
  std::normal_distribution<double> step(0, 2.0);
  for (int tag = 0; tag < 20; ++tag) {
    double x = pos(rng), y = pos(rng);
    for (int i = 0; i < 150; ++i) {
      x = std::clamp(x + step(rng), -10.0, 210.0);
      y = std::clamp(y + step(rng), -10.0, 210.0);
      const auto f = fix("tag" + std::to_string(tag), x, y, i * 0.5);
      auto e = indexed.update(f);
      got.insert(got.end(), e.begin(), e.end());
      for (auto& s : single) {
        e = s.update(f);
        want.insert(want.end(), e.begin(), e.end());
      }
    }
  }
  auto key = [](const FenceEventRecord& e) {
    return std::tie(e.tag_id, e.event_ns, e.zone_id, e.kind);
  };
  auto by_key = [&](const FenceEventRecord& a, const FenceEventRecord& b) {
    return key(a) < key(b);
  };
  std::sort(got.begin(), got.end(), by_key);
  std::sort(want.begin(), want.end(), by_key);
  ASSERT_GT(want.size(), 50u);  // the walk does cross zones
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) EXPECT_TRUE(key(got[i]) == key(want[i])) << i;
}

}  // namespace
}  // namespace landmarc::hub
