// Test tool: an independent subscriber that checks every estimate on
// landmarc/locations was computed with the calibration of its own window.
// It records every calibration snapshot by (aggregator run, epoch) and every
// tracking-tag vector of landmarc/internal/signals with the (run, epoch) it
// names, and at the end recomputes each estimate with LANDMARC from that
// snapshot. Prints one line:
//   checked N mismatched M unmatched U windows W duplicates D
// (unmatched: no signals sample or snapshot seen for it; duplicates: a
// (tag, window) estimated more than once).

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <map>
#include <set>

#include "landmarc.h"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/locator_service/locator_service.hpp"
#include "landmarc/site.hpp"
#include "landmarcPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

using namespace landmarc;
namespace ldds = landmarc::dds;

namespace {

struct Vector {
  std::uint64_t incarnation, epoch;
  bool tumbling;
  std::vector<double> values;
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Checks every estimate against the calibration of its window",
               "calibration_checker"};
  ldds::CommonOptions common;
  double duration_s = 10;
  ldds::add_common_options(app, common, true);
  app.add_option("--duration", duration_s, "Record for this many seconds, then check")
      ->capture_default_str();
  return ldds::run_service(app, argc, argv, "checker", common, [&](ldds::StopSource& stop) {
    ldds::load_qos_profiles(common.qos_profiles);
    const Site site = load_site(common.site);
    ldds::Node node({common.domain, "calibration_checker", common.transport});
    auto locations = node.reader<LocationEstimatePubSubType>(ldds::kLocations);
    auto snapshots = node.reader<bus::CalibrationSnapshotPubSubType>(ldds::kCalibration);
    auto signals = node.reader<bus::TrackingSignalsPubSubType>(ldds::kSignals);
    std::map<std::pair<std::uint64_t, std::uint64_t>, LandmarcLocator> calibrations;
    std::map<std::pair<std::string, std::uint64_t>, std::vector<Vector>> vectors;
    std::map<std::pair<std::string, std::uint64_t>, std::vector<LocationEstimate>> estimates;
    auto drain = [&] {
      snapshots.drain([&](const bus::CalibrationSnapshot& s, const auto&) {
        std::string error;
        if (auto refs = locator_service::reference_set_of(site, s, error))
          calibrations.insert_or_assign({s.incarnation(), s.epoch()},
                                        LandmarcLocator(site.k, std::move(*refs)));
        else
          spdlog::error("{}", error);
      });
      signals.drain([&](const bus::TrackingSignals& s, const auto&) {
        for (const auto& t : s.tags())
          vectors[{t.tag_id().to_string(), ldds::to_stamp_ns(t.time_s())}].push_back(
              {s.incarnation(), s.calibration_epoch(), s.tumbling(),
               std::vector<double>(t.values().begin(), t.values().end())});
      });
      locations.drain([&](const LocationEstimate& e, const auto&) {
        estimates[{e.tag_id().to_string(), e.stamp_ns()}].push_back(e);
      });
    };
    ldds::Dispatcher dispatcher;
    const auto stop_registration = stop.on_stop([&] { dispatcher.stop(); });
    dispatcher.add(locations.get(), drain);
    dispatcher.add(snapshots.get(), drain);
    dispatcher.add(signals.get(), drain);
    const auto start = std::chrono::steady_clock::now();
    bool announced = false;
    dispatcher.run(std::chrono::milliseconds(20), [&] {
      if (!announced && locations.matched() > 0 && signals.matched() > 0) {
        spdlog::info("matched");
        announced = true;
      }
      if (std::chrono::steady_clock::now() - start > std::chrono::duration<double>(duration_s))
        dispatcher.stop();
    });
    drain();
    std::size_t checked = 0, mismatched = 0, unmatched = 0, duplicates = 0;
    std::set<std::uint64_t> windows;
    for (const auto& [key, list] : estimates) {
      duplicates += list.size() - 1;
      const auto& e = list.front();
      auto v = vectors.find(key);
      if (v == vectors.end()) {
        ++unmatched;
        continue;
      }
      // The estimate must be what one of the window's vectors gives with
      // its own run's snapshot (a restart may compute a window twice).
      bool any_snapshot = false, matches = false;
      for (const auto& candidate : v->second) {
        auto c = calibrations.find({candidate.incarnation, candidate.epoch});
        if (c == calibrations.end()) continue;
        any_snapshot = true;
        const auto loc = c->second.locate(Eigen::Map<const Eigen::VectorXd>(
            candidate.values.data(), static_cast<Eigen::Index>(candidate.values.size())));
        const Vec3 p(e.position().x(), e.position().y(), e.position().z());
        bool same = (loc.position - p).norm() < 1e-9 &&
                    static_cast<std::size_t>(loc.count) == e.neighbors().size();
        for (int n = 0; same && n < loc.count; ++n)
          same = e.neighbors()[static_cast<std::size_t>(n)].to_string() ==
                 site.reference_tags[loc.neighbors[static_cast<std::size_t>(n)]].id;
        matches = matches || same;
      }
      if (!any_snapshot) {
        ++unmatched;
        continue;
      }
      ++checked;
      windows.insert(key.second);
      if (!matches) {
        ++mismatched;
        if (mismatched <= 5)
          spdlog::warn("tag {} window stamp {}: not the answer of its window's calibration",
                       key.first, key.second);
      }
    }
    std::printf("checked %zu mismatched %zu unmatched %zu windows %zu duplicates %zu\n", checked,
                mismatched, unmatched, windows.size(), duplicates);
    std::fflush(stdout);
    return ldds::kExitOk;
  });
}
