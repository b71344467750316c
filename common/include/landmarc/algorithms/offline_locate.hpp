#pragma once
// Offline location through the algorithm seam: the windows of a readings
// file in time order, the calibration carried forward (CONTRACT 5.3) and
// rebuilt only when a reference tag's vector changed.

#include <optional>
#include <vector>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/signals.hpp"

namespace landmarc::algorithms {

struct LocatedWindows {
  std::vector<Estimate> estimates;  // as landmarc::locate_windows orders them
  std::vector<double> error_m;      // estimated error of each estimate (NaN: none)
};

LocatedWindows locate_windows(const std::vector<WindowSignals>& windows, const Site& site,
                              const TagTable& tags, Locator& locator);

// Fraction of the estimates with truth whose true error is at most their
// estimated error; nullopt when no estimate carries one.
std::optional<double> fraction_within_estimate(const LocatedWindows& located,
                                               const TruthFile& truth,
                                               std::optional<double> window_s);

}  // namespace landmarc::algorithms
