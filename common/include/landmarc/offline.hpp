#pragma once
// Offline LANDMARC over a whole readings file: windows, calibration carried
// forward, and one estimate per tracking tag heard in each window.

#include <optional>
#include <span>
#include <vector>

#include "landmarc/csv.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/signals.hpp"

namespace landmarc {

struct LocateOptions {
  std::optional<double> window_s;
  int k = 4;
  unsigned threads = 1;  // locator threads; 0 = the machine's cores
};

// Estimates in window order; within a window, in tag-table order (the site's
// tracking tags first, then other tags as first seen). Tags heard in a window
// before any reference tag was ever heard get no estimate.
std::vector<Estimate> locate_windows(const std::vector<WindowSignals>& windows, const Site& site,
                                     const TagTable& tags, int k);
// The same, each window's tags spread over `pool` (same answers, bit for bit).
std::vector<Estimate> locate_windows(const std::vector<WindowSignals>& windows, const Site& site,
                                     const TagTable& tags, int k, WorkerPool* pool);

std::vector<Estimate> locate_readings(std::span<const Reading> readings, const Site& site,
                                      const TagTable& tags, const LocateOptions& options);

Estimate to_estimate(const Location& loc, double window_start_s, const std::string& tag_id,
                     const Site& site);

}  // namespace landmarc
