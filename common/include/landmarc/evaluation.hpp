#pragma once
// Error of estimates against ground truth (CONTRACT section 6) and the
// summary figures: count, mean, p50, p90, max.

#include <optional>
#include <string>
#include <vector>

#include "landmarc/csv.hpp"

namespace landmarc {

struct ErrorStats {
  std::size_t count = 0;
  double mean_m = 0, p50_m = 0, p90_m = 0, max_m = 0;
};

// Linear-interpolation percentile (numpy's default); q in [0, 1]. Selects
// the two order statistics it needs (linear time), the values a sort gives.
double percentile(std::vector<double> values, double q);
ErrorStats summarize(const std::vector<double>& errors);

// The latest `capacity` errors, the oldest replaced first, with their
// summary at hand after every one: summarize() of them, bit for bit, for a
// sorted insertion per error instead of a selection over all of them (an
// alarm that follows every estimate reads it each time). Non-finite errors
// are not kept.
class RecentErrors {
 public:
  explicit RecentErrors(std::size_t capacity);
  void add(double error);
  ErrorStats stats() const;
  std::size_t size() const { return ring_.size(); }

 private:
  std::size_t capacity_;
  std::vector<double> ring_;  // in arrival order, as summarize() would sum them
  std::size_t next_ = 0;      // the slot the next error replaces once full
  std::vector<double> sorted_;
};

// The true position an estimate of window [t0, t0 + W) is compared with;
// without a window, the mean of all rows. nullopt when the tag has no truth.
std::optional<Vec3> truth_for(const TruthFile& truth, const std::string& tag_id, double t0,
                              std::optional<double> window_s);

// Distance of each estimate that has truth; tags without truth are counted.
struct ErrorList {
  std::vector<double> errors;
  std::size_t without_truth = 0;
};
ErrorList estimate_errors(const std::vector<Estimate>& estimates, const TruthFile& truth,
                          std::optional<double> window_s);

}  // namespace landmarc
