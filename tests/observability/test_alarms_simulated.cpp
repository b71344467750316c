// Alarms on simulated radio data of the paper's testbed: a reader switched
// off, a reference tag moved, a partition put up mid-run. The locator and
// the alarm engine always see the site as configured; the radio world
// changes underneath, as it would in a real room.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <deque>
#include <functional>
#include <memory>

#include "landmarc/alarms.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/offline.hpp"
#include "landmarc/signals.hpp"
#include "landmarc/simulator.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"

namespace landmarc {
namespace {

const std::string kSites = LANDMARC_SITES_DIR;
constexpr double kWindow = 240;  // one scan cycle of the paper's power-level readers
constexpr std::uint64_t kSeed = 7;

Site site_file(const std::string& name) { return load_site(kSites + "/" + name + ".json"); }

// Which simulated world the readers are in at a given time, and which of its
// readings reach the monitor.
struct World {
  std::shared_ptr<Site> radio;  // kept alive for the simulator
  std::unique_ptr<Simulator> simulator;
};

struct Run {
  std::vector<Alarm> transitions;
  std::vector<std::string> log;  // per window figures, printed when a test fails
  std::string dump() const {
    std::string out;
    for (const auto& l : log) out += l + "\n";
    for (const auto& a : transitions)
      out += fmt::format("{} {} {} at {}\n", a.active ? "RAISED" : "cleared", to_string(a.kind),
                         a.subject, a.active ? a.raised_s : a.cleared_s.value_or(-1));
    return out;
  }
  int count(AlarmKind kind, const std::string& subject, bool raised) const {
    int n = 0;
    for (const auto& a : transitions)
      if (a.kind == kind && a.subject == subject && a.active == raised) ++n;
    return n;
  }
  int count_kind(AlarmKind kind, bool raised, double from, double to) const {
    int n = 0;
    for (const auto& a : transitions) {
      const double t = a.active ? a.raised_s : a.cleared_s.value_or(-1);
      if (a.kind == kind && a.active == raised && t >= from && t < to) ++n;
    }
    return n;
  }
};

// Runs the monitor's alarm pipeline over `windows` windows. `world_at(t)`
// picks the world whose readings are used in the window starting at t;
// `keep` filters single readings (a reader switched off).
Run monitor(const Site& site, std::vector<World>& worlds, int windows, double kWindow,
            const std::function<std::size_t(double)>& world_at,
            const std::function<bool(const Reading&)>& keep, AlarmThresholds thresholds) {
  Run run;
  AlarmEngine engine(site, thresholds);
  TagTable tags(site);
  CalibrationTable calibration(site);
  std::deque<double> recent;
  for (int w = 0; w < windows; ++w) {
    const double start = w * kWindow, end = start + kWindow;
    std::vector<std::vector<Reading>> produced(worlds.size());
    for (std::size_t i = 0; i < worlds.size(); ++i) worlds[i].simulator->advance(end, produced[i]);
    std::vector<Reading> readings;
    for (const auto& r : produced[world_at(start)])
      if (keep(r)) readings.push_back(r);
    for (const auto& r : readings) {
      engine.reader_heard(site.readers[r.reader].id, r.time_s);
      engine.tag_heard(tags.id(r.tag), r.time_s);
    }
    // Readings are stamped at the end of the scan cycle: window them by cycle.
    SignalAccumulator acc(site.reader_count(), site.missing_value);
    for (const auto& r : readings) acc.add(r.tag, r.reader, r.value);
    const auto signals = acc.take(w, start);
    calibration.update(signals);
    const LandmarcLocator locator(site.k, calibration.candidates());
    std::vector<double> errors;
    for (std::size_t c = 0; c < signals.tags.size(); ++c) {
      const auto tag = signals.tags[c];
      if (tags.is_reference(tag) || locator.reference_count() == 0) continue;
      const auto loc = locator.locate(signals.vectors.col(static_cast<Eigen::Index>(c)));
      const auto i = site.tracking_index(tags.id(tag));
      if (!i || !site.tracking_tags[*i].position) continue;
      const double e = (loc.position - *site.tracking_tags[*i].position).norm();
      recent.push_back(e);
      errors.push_back(e);
    }
    while (recent.size() > 8 * 4) recent.pop_front();  // the last four windows of 8 tags
    const auto stats = summarize(std::vector<double>(recent.begin(), recent.end()));
    engine.accuracy("all", stats, end);
    std::string loo_line;
    for (const auto& e : leave_one_out_errors(calibration, site, site.k)) {
      engine.reference_sample(site.reference_tags[e.reference].id, e.error_m,
                              calibration.vectors().col(e.reference), end);
      loo_line += fmt::format(" {:.1f}", e.error_m);
    }
    const auto events = engine.evaluate(end);
    run.transitions.insert(run.transitions.end(), events.begin(), events.end());
    run.log.push_back(fmt::format("t={:>6} world={} readings={:>3} p90={:.2f} loo:{}", start,
                                  world_at(start), readings.size(), stats.p90_m, loo_line));
  }
  return run;
}

std::vector<World> worlds_of(std::vector<Site> radios) {
  std::vector<World> worlds;
  for (auto& s : radios) {
    World w;
    w.radio = std::make_shared<Site>(std::move(s));
    w.simulator = std::make_unique<Simulator>(*w.radio, kSeed);
    worlds.push_back(std::move(w));
  }
  return worlds;
}

TEST(SimulatedAlarms, ReaderSwitchedOffIsRaisedOnceAndClearedWhenBack) {
  const Site site = site_file("paper-standard");
  auto worlds = worlds_of({site});
  const auto r2 = *site.reader_index("R2");
  // R2 off for windows 10..19.
  const auto run = monitor(
      site, worlds, 30, kWindow, [](double) { return 0; },
      [&](const Reading& r) {
        return !(r.reader == r2 && r.time_s >= 10 * kWindow && r.time_s < 20 * kWindow);
      },
      thresholds_for_interval(kWindow));
  EXPECT_EQ(run.count(AlarmKind::ReaderSilent, "R2", true), 1) << run.dump();
  EXPECT_EQ(run.count(AlarmKind::ReaderSilent, "R2", false), 1) << run.dump();
  for (const auto& a : run.transitions) {
    if (a.kind != AlarmKind::ReaderSilent) continue;
    EXPECT_EQ(a.subject, "R2") << run.dump();
    if (a.active) {
      EXPECT_GT(a.raised_s, 10 * kWindow + 3 * kWindow - 1) << run.dump();
      EXPECT_LT(a.raised_s, 20 * kWindow) << run.dump();
    } else {
      EXPECT_GE(*a.cleared_s, 20 * kWindow) << run.dump();
    }
  }
  // The radio world itself did not change: no tag went silent.
  EXPECT_EQ(run.count_kind(AlarmKind::TrackingTagSilent, true, 0, 1e9), 0) << run.dump();
  EXPECT_EQ(run.count_kind(AlarmKind::ReferenceTagSilent, true, 0, 1e9), 0) << run.dump();
}

TEST(SimulatedAlarms, MovedReferenceTagJumpsAndClearsWhenPutBack) {
  const Site site = site_file("paper-standard-rssi");
  const double kWindow = 60;
  Site moved = site;
  const auto ref = *site.reference_index("REF06");
  moved.reference_tags[ref].position = Vec3(4.5, 4.5, 0);  // from (2, 2) to a far corner
  moved.index();
  auto worlds = worlds_of({site, moved});
  // Moved during windows 12..23, back in place afterwards.
  const auto run = monitor(
      site, worlds, 36, kWindow, [=](double t) { return t >= 12 * kWindow && t < 24 * kWindow ? 1 : 0; },
      [](const Reading&) { return true; }, thresholds_for_interval(kWindow));
  EXPECT_EQ(run.count_kind(AlarmKind::ReferenceTagJump, true, 0, 12 * kWindow), 0) << run.dump();
  EXPECT_EQ(run.count(AlarmKind::ReferenceTagJump, "REF06", true), 1) << run.dump();
  EXPECT_EQ(run.count(AlarmKind::ReferenceTagJump, "REF06", false), 1) << run.dump();
  for (const auto& a : run.transitions) {
    if (a.kind != AlarmKind::ReferenceTagJump || a.subject != "REF06") continue;
    if (a.active) {
      EXPECT_GE(a.raised_s, 12 * kWindow) << run.dump();
    } else {
      EXPECT_GE(*a.cleared_s, 24 * kWindow) << run.dump();
    }
  }
}

TEST(SimulatedAlarms, PartitionPutUpMidRunMakesBlockedReferenceTagsJump) {
  const Site site = site_file("paper-standard-rssi");
  const double kWindow = 60;
  Site partitioned = site;
  partitioned.simulation = site_file("paper-partition").simulation;
  auto worlds = worlds_of({site, partitioned});
  // Partition up during windows 12..23.
  const auto run = monitor(
      site, worlds, 36, kWindow, [=](double t) { return t >= 12 * kWindow && t < 24 * kWindow ? 1 : 0; },
      [](const Reading&) { return true; }, thresholds_for_interval(kWindow));
  EXPECT_EQ(run.count_kind(AlarmKind::ReferenceTagJump, true, 0, 12 * kWindow), 0) << run.dump();
  const int blocked = run.count(AlarmKind::ReferenceTagJump, "REF12", true) +
                      run.count(AlarmKind::ReferenceTagJump, "REF16", true);
  EXPECT_GE(blocked, 1) << run.dump();
  // Each jump is raised once while the partition stands and cleared once
  // after it is gone; nothing is left raised.
  for (const auto& r : site.reference_tags) {
    EXPECT_LE(run.count(AlarmKind::ReferenceTagJump, r.id, true), 1) << run.dump();
    EXPECT_EQ(run.count(AlarmKind::ReferenceTagJump, r.id, true),
              run.count(AlarmKind::ReferenceTagJump, r.id, false))
        << r.id << "\n" << run.dump();
  }
  EXPECT_EQ(run.count_kind(AlarmKind::ReferenceTagJump, false, 0, 24 * kWindow), 0) << run.dump();
}

}  // namespace
}  // namespace landmarc
