#include "landmarc/evaluation.hpp"

#include <algorithm>
#include <cmath>

namespace landmarc {

double percentile(std::vector<double> values, double q) {
  if (values.empty()) return 0.0;
  std::sort(values.begin(), values.end());
  const double pos = q * static_cast<double>(values.size() - 1);
  const auto lo = static_cast<std::size_t>(std::floor(pos));
  const auto hi = std::min(lo + 1, values.size() - 1);
  const double frac = pos - static_cast<double>(lo);
  return values[lo] + (values[hi] - values[lo]) * frac;
}

ErrorStats summarize(const std::vector<double>& errors) {
  ErrorStats s;
  s.count = errors.size();
  if (errors.empty()) return s;
  double sum = 0;
  for (double e : errors) sum += e;
  s.mean_m = sum / static_cast<double>(errors.size());
  s.p50_m = percentile(errors, 0.5);
  s.p90_m = percentile(errors, 0.9);
  s.max_m = *std::max_element(errors.begin(), errors.end());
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
