#include "landmarc/evaluation.hpp"

#include <algorithm>
#include <cmath>

namespace landmarc {

namespace {
// The q-percentile of values[from, end), whose elements before `from` are
// all no larger than the rest. Selects the two order statistics it
// interpolates between instead of sorting: the same values, linear time.
double percentile_in_place(std::vector<double>& values, std::size_t from, double q) {
  const double pos = q * static_cast<double>(values.size() - 1);
  const auto lo = std::max(from, static_cast<std::size_t>(std::floor(pos)));
  const auto at = values.begin() + static_cast<std::ptrdiff_t>(lo);
  std::nth_element(values.begin() + static_cast<std::ptrdiff_t>(from), at, values.end());
  const double low = *at;
  const double high = lo + 1 < values.size() ? *std::min_element(at + 1, values.end()) : low;
  const double frac = pos - static_cast<double>(lo);
  return low + (high - low) * frac;
}

// The count and the mean, summed in the list's order.
ErrorStats count_and_mean(const std::vector<double>& errors) {
  ErrorStats s;
  s.count = errors.size();
  if (errors.empty()) return s;
  double sum = 0;
  for (double e : errors) sum += e;
  s.mean_m = sum / static_cast<double>(errors.size());
  return s;
}
}  // namespace

double percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  return percentile_in_place(values, 0, q);
}

ErrorStats summarize(const std::vector<double>& errors) {
  ErrorStats s = count_and_mean(errors);
  if (errors.empty()) return s;
  std::vector<double> work = errors;
  s.p50_m = percentile_in_place(work, 0, 0.5);
  // Selecting the median left every element before it no larger than it.
  const auto median_at =
      static_cast<std::size_t>(std::floor(0.5 * static_cast<double>(work.size() - 1)));
  s.p90_m = percentile_in_place(work, median_at, 0.9);
  s.max_m = *std::max_element(errors.begin(), errors.end());
  return s;
}

RecentErrors::RecentErrors(std::size_t capacity) : capacity_(std::max<std::size_t>(1, capacity)) {}

void RecentErrors::add(double error) {
  if (!std::isfinite(error)) return;
  if (ring_.size() < capacity_) {
    ring_.push_back(error);
  } else {
    double& oldest = ring_[next_];
    sorted_.erase(std::lower_bound(sorted_.begin(), sorted_.end(), oldest));
    oldest = error;
    next_ = (next_ + 1) % capacity_;
  }
  sorted_.insert(std::upper_bound(sorted_.begin(), sorted_.end(), error), error);
}

ErrorStats RecentErrors::stats() const {
  ErrorStats s = count_and_mean(ring_);
  if (ring_.empty()) return s;
  // The interpolation of percentile_in_place, between neighbours of the order.
  auto at = [this](double q) {
    const double pos = q * static_cast<double>(sorted_.size() - 1);
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const double low = sorted_[lo];
    const double high = lo + 1 < sorted_.size() ? sorted_[lo + 1] : low;
    return low + (high - low) * (pos - static_cast<double>(lo));
  };
  s.p50_m = at(0.5);
  s.p90_m = at(0.9);
  s.max_m = sorted_.back();
  return s;
}

std::optional<Vec3> truth_for(const TruthFile& truth, const std::string& tag_id, double t0,
                              std::optional<double> window_s) {
  auto it = truth.by_tag.find(tag_id);
  if (it == truth.by_tag.end() || it->second.empty()) return std::nullopt;
  const auto& rows = it->second;  // sorted by time
  auto mean_of = [](auto begin, auto end) {
    Vec3 sum = Vec3::Zero();
    for (auto r = begin; r != end; ++r) sum += r->position;
    return Vec3(sum / static_cast<double>(end - begin));
  };
  if (!window_s) return mean_of(rows.begin(), rows.end());
  const double t1 = t0 + *window_s;
  auto by_time = [](const TruthRow& r, double t) { return r.time_s < t; };
  auto first = std::lower_bound(rows.begin(), rows.end(), t0, by_time);
  auto last = std::lower_bound(rows.begin(), rows.end(), t1, by_time);
  if (first != last) return mean_of(first, last);
  if (last != rows.begin()) return std::prev(last)->position;  // latest row before t0 + W
  return rows.front().position;
}

ErrorList estimate_errors(const std::vector<Estimate>& estimates, const TruthFile& truth,
                          std::optional<double> window_s) {
  ErrorList out;
  out.errors.reserve(estimates.size());
  for (const auto& e : estimates) {
    auto t = truth_for(truth, e.tag_id, e.window_start_s, window_s);
    if (!t) {
      ++out.without_truth;
      continue;
    }
    out.errors.push_back((e.position - *t).norm());
  }
  return out;
}

}  // namespace landmarc
