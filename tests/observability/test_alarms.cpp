// Alarm engine with synthetic inputs: each alarm raised once, cleared once,
// and not flapping at the limit.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cmath>
#include <functional>
#include <stdexcept>

#include "landmarc/alarms.hpp"
#include "landmarc/site.hpp"

namespace landmarc {
namespace {

Site small_site() {
  return parse_site(R"({
    "name": "alarm-test", "signal": "RSSI_DBM",
    "readers": [{"id": "R1", "position": {"x": 0, "y": 0}},
                {"id": "R2", "position": {"x": 4, "y": 0}}],
    "reference_tags": [{"id": "A", "position": {"x": 1, "y": 1}},
                       {"id": "B", "position": {"x": 3, "y": 1}}],
    "tracking_tags": [{"id": "T1", "position": {"x": 2, "y": 2}}]
  })",
                    "alarm-test.json");
}

struct Tally {
  int raised = 0;
  int cleared = 0;
  std::optional<double> raised_at, cleared_at;
};

Tally tally(const std::vector<Alarm>& events, AlarmKind kind, const std::string& subject) {
  Tally t;
  for (const auto& a : events) {
    if (a.kind != kind || a.subject != subject || a.update) continue;
    if (a.active) {
      ++t.raised;
      t.raised_at = a.raised_s;
    } else {
      ++t.cleared;
      t.cleared_at = a.cleared_s;
    }
  }
  return t;
}

void append(std::vector<Alarm>& all, std::vector<Alarm> more) {
  all.insert(all.end(), more.begin(), more.end());
}

// Everything heard every second in [from, to), except what `silent` says.
void run(AlarmEngine& engine, const Site& site, double from, double to,
         const std::function<bool(const std::string&, double)>& silent,
         std::vector<Alarm>& events) {
  for (double t = from; t < to; t += 1.0) {
    for (const auto& r : site.readers)
      if (!silent(r.id, t)) engine.reader_heard(r.id, t);
    for (const auto& r : site.reference_tags)
      if (!silent(r.id, t)) engine.tag_heard(r.id, t);
    for (const auto& r : site.tracking_tags)
      if (!silent(r.id, t)) engine.tag_heard(r.id, t);
    append(events, engine.evaluate(t));
  }
}

TEST(AlarmKinds, NamesRoundTrip) {
  for (std::size_t i = 0; i < kAlarmKindCount; ++i) {
    const auto kind = static_cast<AlarmKind>(i);
    EXPECT_EQ(alarm_kind_from_string(to_string(kind)), kind);
  }
  EXPECT_FALSE(alarm_kind_from_string("no_such_alarm"));
}

TEST(AlarmEngine, ReaderSilentRaisedOnceAndClearedWhenHeardAgain) {
  const Site site = small_site();
  AlarmThresholds th;
  th.reader_silent_s = 30;
  AlarmEngine engine(site, th);
  std::vector<Alarm> events;
  // R2 is switched off from t = 100 to t = 200.
  run(
      engine, site, 0, 300,
      [](const std::string& id, double t) { return id == "R2" && t >= 100 && t < 200; }, events);
  const auto r2 = tally(events, AlarmKind::ReaderSilent, "R2");
  EXPECT_EQ(r2.raised, 1);
  EXPECT_EQ(r2.cleared, 1);
  ASSERT_TRUE(r2.raised_at && r2.cleared_at);
  EXPECT_GT(*r2.raised_at - 99, 30);  // last heard at 99: raised only past the threshold
  EXPECT_LT(*r2.raised_at - 99, 32);
  EXPECT_GE(*r2.cleared_at, 200);
  EXPECT_LT(*r2.cleared_at, 202);
  EXPECT_EQ(tally(events, AlarmKind::ReaderSilent, "R1").raised, 0);
  EXPECT_TRUE(engine.active().empty());
  ASSERT_EQ(engine.all().size(), 1u);
  EXPECT_FALSE(engine.all()[0].active);
  EXPECT_NE(engine.all()[0].message.find("R2"), std::string::npos);
}

TEST(AlarmEngine, ReaderNeverHeardIsRaisedAfterTheThresholdFromStart) {
  const Site site = small_site();
  AlarmThresholds th;
  th.reader_silent_s = 10;
  AlarmEngine engine(site, th);
  std::vector<Alarm> events;
  run(
      engine, site, 0, 20, [](const std::string& id, double) { return id == "R1"; }, events);
  const auto r1 = tally(events, AlarmKind::ReaderSilent, "R1");
  EXPECT_EQ(r1.raised, 1);
  ASSERT_TRUE(r1.raised_at);
  EXPECT_GT(*r1.raised_at, 10);
  EXPECT_NE(engine.active().at(0).message.find("never heard"), std::string::npos);
}

TEST(AlarmEngine, TrackingAndReferenceTagSilence) {
  const Site site = small_site();
  AlarmThresholds th;
  th.tracking_silent_s = 20;
  th.reference_silent_s = 40;
  AlarmEngine engine(site, th);
  std::vector<Alarm> events;
  run(
      engine, site, 0, 200,
      [](const std::string& id, double t) {
        return (id == "T1" && t >= 50 && t < 100) || (id == "B" && t >= 20 && t < 150);
      },
      events);
  const std::string tracking(kSilentTrackingSubject);
  const auto t1 = tally(events, AlarmKind::TrackingTagSilent, tracking);
  EXPECT_EQ(t1.raised, 1);
  EXPECT_EQ(t1.cleared, 1);
  ASSERT_TRUE(t1.raised_at);
  EXPECT_GT(*t1.raised_at, 49 + 20);
  for (const auto& a : events) {
    if (a.kind == AlarmKind::TrackingTagSilent && a.active) {
      EXPECT_EQ(a.examples, std::vector<std::string>{"T1"});  // B is a reference tag
    }
  }
  const auto b = tally(events, AlarmKind::ReferenceTagSilent, "B");
  EXPECT_EQ(b.raised, 1);
  EXPECT_EQ(b.cleared, 1);
  ASSERT_TRUE(b.raised_at);
  EXPECT_GT(*b.raised_at, 19 + 40);
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagSilent, "A").raised, 0);
}

TEST(AlarmEngine, TagsOutsideTheSiteAreTrackedOnceHeard) {
  const Site site = small_site();
  AlarmThresholds th;
  th.tracking_silent_s = 5;
  AlarmEngine engine(site, th);
  engine.tag_heard("T1", 0);
  engine.tag_heard("VISITOR", 0);
  engine.tag_heard("T1", 10);
  const auto events = engine.evaluate(10);
  ASSERT_EQ(tally(events, AlarmKind::TrackingTagSilent, std::string(kSilentTrackingSubject)).raised,
            1);
  // Only the visitor: T1 was heard, NEVER_SEEN is neither in the site nor the data.
  EXPECT_EQ(events.at(0).examples, std::vector<std::string>{"VISITOR"});
  EXPECT_EQ(events.at(0).value, 1);
}

// Many silent tracking tags are one alarm: the count, the longest silent
// named (at most kSilentExamples), its figures updated while it is raised,
// cleared once every tag is heard again.
TEST(AlarmEngine, SilentTrackingTagsAreOneAlarmWithACountAndExamples) {
  std::string json = R"({"name": "many", "readers": [{"id": "R1", "position": {"x": 0, "y": 0}}],
      "reference_tags": [{"id": "A", "position": {"x": 1, "y": 1}}], "tracking_tags": [)";
  for (int i = 0; i < 50; ++i)
    json += fmt::format(R"({}{{"id": "T{:02}", "position": {{"x": 2, "y": 2}}}})", i ? "," : "", i);
  json += "]}";
  const Site site = parse_site(json, "many.json");
  AlarmThresholds th;
  th.tracking_silent_s = 5;
  AlarmEngine engine(site, th);
  // T00..T29 last heard at 0, T30..T49 (in reverse) at 1..20: the earliest heard are the longest
  // silent.
  for (int i = 0; i < 30; ++i) engine.tag_heard(fmt::format("T{:02}", i), 0);
  for (int i = 30; i < 50; ++i) engine.tag_heard(fmt::format("T{:02}", i), 50 - i);
  engine.reader_heard("R1", 20);
  engine.tag_heard("A", 20);
  auto events = engine.evaluate(20);
  // Silent more than 5 s: heard before 15, that is T00..T29 and T36..T49.
  ASSERT_EQ(events.size(), 1u);
  const Alarm raised = events[0];
  EXPECT_EQ(raised.subject, kSilentTrackingSubject);
  EXPECT_TRUE(raised.active);
  EXPECT_FALSE(raised.update);
  EXPECT_EQ(raised.value, 44);
  ASSERT_EQ(raised.examples.size(), kSilentExamples);
  EXPECT_EQ(raised.examples.front(), "T00");  // ties (all heard at 0) in site order
  EXPECT_EQ(raised.examples.back(), fmt::format("T{:02}", kSilentExamples - 1));
  EXPECT_NE(raised.message.find("44 tracking tags"), std::string::npos) << raised.message;
  EXPECT_NE(raised.message.find("and 34 more"), std::string::npos) << raised.message;
  EXPECT_EQ(engine.all().size(), 1u);
  // Unchanged: nothing to say.
  EXPECT_TRUE(engine.evaluate(20).empty());
  // At 21 T35 is silent too, and T00..T09 are heard again: fewer silent, other
  // examples, the same alarm.
  for (int i = 0; i < 10; ++i) engine.tag_heard(fmt::format("T{:02}", i), 21);
  events = engine.evaluate(21);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_TRUE(events[0].update);
  EXPECT_EQ(events[0].value, 35);
  EXPECT_EQ(events[0].examples.front(), "T10");
  EXPECT_EQ(events[0].raised_s, raised.raised_s);
  // Everything heard: cleared once.
  for (const auto& t : site.tracking_tags) engine.tag_heard(t.id, 22);
  events = engine.evaluate(22);
  ASSERT_EQ(events.size(), 1u);
  EXPECT_FALSE(events[0].active);
  EXPECT_TRUE(events[0].examples.empty());
  EXPECT_TRUE(engine.active().empty());
}

TEST(AlarmEngine, ReferenceJumpAgainstLearntBaseline) {
  const Site site = small_site();
  AlarmThresholds th;  // baseline of 5, factor 2, margin 0.75, raise/clear after 2, ratio 0.8
  AlarmEngine engine(site, th);
  double t = 0;
  for (double e : {0.4, 0.5, 0.6, 0.5, 0.5}) engine.reference_error("A", e, t++);
  ASSERT_TRUE(engine.baseline("A"));
  EXPECT_DOUBLE_EQ(*engine.baseline("A"), 0.5);
  EXPECT_FALSE(engine.baseline("B"));  // never fed: still learning
  std::vector<Alarm> events;
  engine.reference_error("A", 2.0, t++);  // one bad sample: not yet
  append(events, engine.evaluate(t));
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagJump, "A").raised, 0);
  engine.reference_error("A", 2.2, t++);
  append(events, engine.evaluate(t));
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagJump, "A").raised, 1);
  ASSERT_EQ(engine.active().size(), 1u);
  EXPECT_DOUBLE_EQ(engine.active()[0].limit, 1.25);  // max(2 * 0.5, 0.5 + 0.75)
  // More bad samples do not raise again; samples inside the band do not clear.
  for (double e : {2.5, 1.2, 1.15, 1.2, 3.0}) engine.reference_error("A", e, t++);
  append(events, engine.evaluate(t));
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagJump, "A").raised, 1);
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagJump, "A").cleared, 0);
  // Back to normal: cleared after two good samples, once.
  for (double e : {0.5, 0.6, 0.5, 0.4}) engine.reference_error("A", e, t++);
  append(events, engine.evaluate(t));
  const auto a = tally(events, AlarmKind::ReferenceTagJump, "A");
  EXPECT_EQ(a.raised, 1);
  EXPECT_EQ(a.cleared, 1);
  EXPECT_TRUE(engine.active().empty());
  // The baseline did not learn from the bad samples.
  EXPECT_LT(*engine.baseline("A"), 0.6);
}

TEST(AlarmEngine, ReferenceSignalShiftIsAJumpEvenWhenTheErrorStaysPut) {
  const Site site = small_site();  // RSSI_DBM: signal_jump defaults to 3 dB
  AlarmEngine engine(site, {});
  Eigen::VectorXd usual(2), shadowed(2);
  usual << -60, -70;
  shadowed << -60, -79;  // 9 dB lost on R2: RMS shift 6.4 dB
  double t = 0;
  for (int i = 0; i < 5; ++i) engine.reference_sample("B", 1.0, usual, t++);
  std::vector<Alarm> events;
  engine.reference_sample("B", 1.0, shadowed, t++);
  engine.reference_sample("B", 1.0, shadowed, t++);
  append(events, engine.evaluate(t));
  ASSERT_EQ(tally(events, AlarmKind::ReferenceTagJump, "B").raised, 1);
  EXPECT_DOUBLE_EQ(engine.active()[0].limit, 3.0);
  EXPECT_NEAR(engine.active()[0].value, std::sqrt((0.0 + 81.0) / 2), 1e-9);
  // A vector of the wrong length is ignored for the signal test.
  engine.reference_sample("B", 1.0, Eigen::VectorXd::Zero(3), t++);
  engine.reference_sample("B", 1.0, usual, t++);
  append(events, engine.evaluate(t));
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagJump, "B").cleared, 1);
}

TEST(AlarmEngine, ValueHoveringAtTheLimitDoesNotFlap) {
  const Site site = small_site();
  AlarmEngine engine(site, {});
  double t = 0;
  for (int i = 0; i < 5; ++i) engine.reference_error("A", 0.5, t++);
  std::vector<Alarm> events;
  // Alternating just above and just below the limit (1.25) never makes two
  // consecutive bad samples.
  for (int i = 0; i < 20; ++i) engine.reference_error("A", i % 2 ? 1.3 : 1.2, t++);
  append(events, engine.evaluate(t));
  EXPECT_EQ(tally(events, AlarmKind::ReferenceTagJump, "A").raised, 0);
  // Once raised, alternating bad and good never makes two consecutive good ones.
  engine.reference_error("A", 2, t++);
  engine.reference_error("A", 2, t++);
  for (int i = 0; i < 20; ++i) engine.reference_error("A", i % 2 ? 2.0 : 0.5, t++);
  append(events, engine.evaluate(t));
  const auto a = tally(events, AlarmKind::ReferenceTagJump, "A");
  EXPECT_EQ(a.raised, 1);
  EXPECT_EQ(a.cleared, 0);
}

TEST(AlarmEngine, AccuracyBound) {
  const Site site = small_site();
  AlarmThresholds th;
  th.accuracy_bound_m = 2.0;  // explicit: the default may change
  th.accuracy_min_count = 8;
  AlarmEngine engine(site, th);
  auto stats = [](std::size_t count, double p90) {
    ErrorStats s;
    s.count = count;
    s.p90_m = p90;
    s.mean_m = p90 / 2;
    return s;
  };
  std::vector<Alarm> events;
  // Too few errors to judge.
  for (int i = 0; i < 5; ++i) engine.accuracy("all", stats(3, 5.0), i);
  append(events, engine.evaluate(5));
  EXPECT_EQ(tally(events, AlarmKind::AccuracyBound, "all").raised, 0);
  engine.accuracy("all", stats(50, 2.5), 6);
  engine.accuracy("all", stats(50, 2.6), 7);
  append(events, engine.evaluate(7));
  EXPECT_EQ(tally(events, AlarmKind::AccuracyBound, "all").raised, 1);
  EXPECT_EQ(tally(events, AlarmKind::AccuracyBound, "reference-loo").raised, 0);
  // 1.7 is below the bound but above the clear level (1.6): stays raised.
  for (int i = 0; i < 5; ++i) engine.accuracy("all", stats(50, 1.7), 8 + i);
  append(events, engine.evaluate(13));
  EXPECT_EQ(tally(events, AlarmKind::AccuracyBound, "all").cleared, 0);
  engine.accuracy("all", stats(50, 1.0), 14);
  engine.accuracy("all", stats(50, 1.1), 15);
  append(events, engine.evaluate(15));
  const auto all = tally(events, AlarmKind::AccuracyBound, "all");
  EXPECT_EQ(all.raised, 1);
  EXPECT_EQ(all.cleared, 1);
}

TEST(AlarmEngine, BadInputIsIgnoredNotFatal) {
  const Site site = small_site();
  AlarmEngine engine(site, {});
  engine.reader_heard("NO_SUCH_READER", 1);
  engine.reader_heard("R1", std::nan(""));
  engine.reference_error("NO_SUCH_TAG", 3, 1);
  engine.reference_error("A", std::nan(""), 1);
  engine.tag_heard("", 1);
  EXPECT_TRUE(engine.evaluate(std::nan("")).empty());
  EXPECT_FALSE(engine.baseline("A"));
}

TEST(AlarmThresholdsValidation, NamesTheField) {
  AlarmThresholds th;
  th.reader_silent_s = -1;
  try {
    validate(th);
    FAIL() << "negative threshold accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("reader_silent_s"), std::string::npos);
  }
  th = {};
  th.clear_ratio = 1.5;
  EXPECT_THROW(validate(th), std::invalid_argument);
  th = {};
  th.jump_factor = 0.5;
  EXPECT_THROW(validate(th), std::invalid_argument);
  th = {};
  th.raise_after = 0;
  EXPECT_THROW(AlarmEngine(small_site(), th), std::invalid_argument);
  EXPECT_NO_THROW(validate(AlarmThresholds{}));
}

// Leave-one-out on a grid whose signal is a smooth function of position: an
// interior tag is found near its spot; a tag whose vector belongs elsewhere
// (moved) gets a large error.
TEST(LeaveOneOut, MovedTagStandsOut) {
  std::string json = R"({"name": "grid", "readers": [
      {"id": "R1", "position": {"x": 0, "y": 0}}, {"id": "R2", "position": {"x": 5, "y": 0}},
      {"id": "R3", "position": {"x": 0, "y": 5}}, {"id": "R4", "position": {"x": 5, "y": 5}}],
      "reference_tags": [)";
  for (int i = 0; i < 5; ++i)
    for (int j = 0; j < 5; ++j)
      json += fmt::format(R"({}{{"id": "G{}{}", "position": {{"x": {}, "y": {}}}}})",
                          i + j ? "," : "", i, j, i + 0.5, j + 0.5);
  json += "]}";
  const Site site = parse_site(json, "grid.json");
  auto signal_at = [&](const Vec3& p) {
    Eigen::VectorXd v(4);
    for (int r = 0; r < 4; ++r)
      v[r] = -40 - 20 * std::log10(1 + (p - *site.readers[r].position).norm());
    return v;
  };
  CalibrationTable table(site);
  for (std::uint32_t j = 0; j < site.reference_tags.size(); ++j)
    table.set(j, signal_at(*site.reference_tags[j].position));
  auto errors = leave_one_out_errors(table, site, 4);
  ASSERT_EQ(errors.size(), site.reference_tags.size());
  const auto centre = *site.reference_index("G22");
  const auto moved = *site.reference_index("G11");
  EXPECT_LT(errors[centre].error_m, 1.0);
  const double before = errors[moved].error_m;
  table.set(moved, signal_at(Vec3(4.5, 4.5, 0)));  // G11 now sits in the far corner
  errors = leave_one_out_errors(table, site, 4);
  EXPECT_GT(errors[moved].error_m, before + 2.0);
  EXPECT_LT(errors[centre].error_m, 1.0);
}

}  // namespace
}  // namespace landmarc
