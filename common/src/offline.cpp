#include "landmarc/offline.hpp"

#include <spdlog/spdlog.h>

namespace landmarc {

Estimate to_estimate(const Location& loc, double window_start_s, const std::string& tag_id,
                     const Site& site) {
  Estimate e{window_start_s, tag_id, loc.position, {}};
  e.neighbors.reserve(static_cast<std::size_t>(loc.count));
  for (int i = 0; i < loc.count; ++i)
    e.neighbors.push_back(site.reference_tags[loc.neighbors[i]].id);
  return e;
}

std::vector<Estimate> locate_windows(const std::vector<WindowSignals>& windows, const Site& site,
                                     const TagTable& tags, int k) {
  return locate_windows(windows, site, tags, k, nullptr);
}

std::vector<Estimate> locate_windows(const std::vector<WindowSignals>& windows, const Site& site,
                                     const TagTable& tags, int k, WorkerPool* pool) {
  std::vector<Estimate> out;
  CalibrationTable calibration(site);
  std::vector<Location> locations;
  for (const auto& w : windows) {
    if (calibration.update(w) == 0 && calibration.heard_count() == 0) continue;
    // Tracking tags are the columns after the reference tags (tags ascend).
    Eigen::Index first = 0;
    while (first < static_cast<Eigen::Index>(w.tags.size()) &&
           tags.is_reference(w.tags[static_cast<std::size_t>(first)]))
      ++first;
    const Eigen::Index n = static_cast<Eigen::Index>(w.tags.size()) - first;
    if (n == 0) continue;
    LandmarcLocator locator(k, calibration.candidates());
    locations.assign(static_cast<std::size_t>(n), Location{});
    locator.locate_batch(w.vectors.middleCols(first, n), locations, pool);
    for (Eigen::Index c = 0; c < n; ++c)
      out.push_back(to_estimate(locations[static_cast<std::size_t>(c)], w.start_s,
                                tags.id(w.tags[static_cast<std::size_t>(first + c)]), site));
  }
  return out;
}

std::vector<Estimate> locate_readings(std::span<const Reading> readings, const Site& site,
                                      const TagTable& tags, const LocateOptions& options) {
  std::size_t out_of_range = 0;
  auto windows = window_signals(readings, site.reader_count(), site.missing_value, options.window_s,
                                &out_of_range);
  if (out_of_range)
    spdlog::warn("{} readings skipped: time_s / window beyond +-2^53 windows (out of range)",
                 out_of_range);
  if (options.threads == 1) return locate_windows(windows, site, tags, options.k, nullptr);
  WorkerPool pool(options.threads);
  return locate_windows(windows, site, tags, options.k, &pool);
}

}  // namespace landmarc
