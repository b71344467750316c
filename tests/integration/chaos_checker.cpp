// Test tool: an independent subscriber for the chaos test. It records every
// detection the gateways publish and every estimate on landmarc/locations,
// and at the end computes what exact LANDMARC gives for each (tracking tag,
// window) from the detections alone (the offline path of `landmarc locate`:
// windows, calibration carried forward, k nearest). It trusts nothing the
// aggregators or locators say about windows or calibration epochs.
//
// Prints one line per window, then a summary:
//   window J rx_ns T expected E once O lost L duplicated D mismatched M
//   total expected E once O lost L duplicated D mismatched M
// rx_ns: wall time the newest detection of the window arrived here. lost: a
// tag of the window without any estimate; duplicated: estimates beyond the
// first; mismatched: an estimate that is not the exact answer of its window.
// The last two windows are left out (the stream may end inside them).

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <cstdio>
#include <map>

#include "landmarc.h"
#include "landmarc/dds/health.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/offline.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"
#include "landmarcPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

using namespace landmarc;
namespace ldds = landmarc::dds;

namespace {

struct Received {
  Vec3 position;
  std::vector<std::string> neighbors;
};

bool same(const Received& r, const Estimate& e) {
  return (r.position - e.position).norm() < 1e-9 && r.neighbors == e.neighbors;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"Checks that every window is estimated once, exactly, from the detections",
               "chaos_checker"};
  ldds::CommonOptions common;
  double window_s = 15;
  ldds::add_common_options(app, common, true);
  app.add_option("--window", window_s, "Tumbling window W in seconds")->capture_default_str();
  return ldds::run_service(app, argc, argv, "chaos-checker", common, [&](ldds::StopSource& stop) {
    ldds::load_qos_profiles(common.qos_profiles);
    const Site site = load_site(common.site);
    TagTable tags(site);
    ldds::Node node({common.domain, "chaos_checker", common.transport});
    auto readings = node.reader<bus::ReadingBatchPubSubType>(ldds::kReadings);
    auto locations = node.reader<LocationEstimatePubSubType>(ldds::kLocations);
    std::vector<Reading> detections;
    std::map<std::int64_t, std::uint64_t> window_rx_ns;
    std::map<std::pair<std::string, std::uint64_t>, std::vector<Received>> estimates;
    auto drain = [&] {
      readings.drain([&](const bus::ReadingBatch& b, const auto&) {
        const auto now = ldds::wall_ns();
        for (const auto& d : b.detections()) {
          const auto reader = site.reader_index(d.reader_id().to_string());
          const auto j = window_index(d.time_s(), window_s);
          if (!reader || !j) continue;
          detections.push_back(
              {d.time_s(), *reader, tags.intern(d.tag_id().to_string()), d.value()});
          window_rx_ns[*j] = now;
        }
      });
      locations.drain([&](const LocationEstimate& e, const auto&) {
        Received r{Vec3(e.position().x(), e.position().y(), e.position().z()), {}};
        for (const auto& n : e.neighbors()) r.neighbors.push_back(n.to_string());
        estimates[{e.tag_id().to_string(), e.stamp_ns()}].push_back(std::move(r));
      });
    };
    ldds::Dispatcher dispatcher;
    const auto registration = stop.on_stop([&] { dispatcher.stop(); });
    dispatcher.add(readings.get(), drain);
    dispatcher.add(locations.get(), drain);
    bool announced = false;
    dispatcher.run(std::chrono::milliseconds(50), [&] {
      if (!announced && readings.matched() > 0 && locations.matched() > 0) {
        spdlog::info("matched");
        announced = true;
      }
    });
    drain();

    struct Tally {
      std::size_t expected = 0, once = 0, lost = 0, duplicated = 0, mismatched = 0;
    };
    std::map<std::int64_t, Tally> per_window;
    const auto exact = locate_readings(detections, site, tags, {window_s, site.k, 1});
    const std::int64_t last = window_rx_ns.empty() ? 0 : window_rx_ns.rbegin()->first;
    for (const auto& e : exact) {
      const auto j = *window_index(e.window_start_s, window_s);
      if (j >= last - 1) continue;
      auto& t = per_window[j];
      ++t.expected;
      const auto it = estimates.find({e.tag_id, ldds::to_stamp_ns(e.window_start_s)});
      if (it == estimates.end()) {
        ++t.lost;
        continue;
      }
      if (it->second.size() == 1) ++t.once;
      t.duplicated += it->second.size() - 1;
      for (const auto& r : it->second)
        if (!same(r, e)) {
          if (t.mismatched++ == 0)
            spdlog::warn("tag {} window {}: an estimate is not its window's exact answer", e.tag_id,
                         j);
        }
    }
    Tally total;
    for (const auto& [j, t] : per_window) {
      std::printf(
          "window %lld rx_ns %llu expected %zu once %zu lost %zu duplicated %zu "
          "mismatched %zu\n",
          static_cast<long long>(j), static_cast<unsigned long long>(window_rx_ns[j]), t.expected,
          t.once, t.lost, t.duplicated, t.mismatched);
      total.expected += t.expected;
      total.once += t.once;
      total.lost += t.lost;
      total.duplicated += t.duplicated;
      total.mismatched += t.mismatched;
    }
    std::printf("total expected %zu once %zu lost %zu duplicated %zu mismatched %zu\n",
                total.expected, total.once, total.lost, total.duplicated, total.mismatched);
    std::fflush(stdout);
    return ldds::kExitOk;
  });
}
