#include "landmarc/algorithms/offline_locate.hpp"

#include <cmath>

#include "landmarc/evaluation.hpp"
#include "landmarc/huge_pages.hpp"
#include "landmarc/offline.hpp"

namespace landmarc::algorithms {

LocatedWindows locate_windows(const std::vector<WindowSignals>& windows, const Site& site,
                              const TagTable& tags, Locator& locator) {
  LocatedWindows out;
  CalibrationTable calibration(site);
  std::shared_ptr<const Calibration> current;
  std::vector<Fix> fixes;
  std::vector<TagTime> ids;
  std::vector<Fix> all;  // every fix, for an algorithm that revises them at the end
  for (const auto& w : windows) {
    const std::size_t changed = calibration.update(w);
    if (changed == 0 && calibration.heard_count() == 0) continue;
    // Tracking tags are the columns after the reference tags (tags ascend).
    std::size_t first = 0;
    while (first < w.tags.size() && tags.is_reference(w.tags[first])) ++first;
    if (changed > 0) current.reset();  // rebuilt when next needed
    const std::size_t n = w.tags.size() - first;
    if (n == 0) continue;
    if (!current) current = locator.calibrate(calibration.candidates());
    if (fixes.capacity() < n) {
      fixes = {};
      fixes.reserve(n);
      advise_huge_pages(fixes.data(), n * sizeof(Fix));  // 432 bytes a tag
    }
    fixes.assign(n, Fix{});
    ids.clear();
    for (std::size_t c = 0; c < n; ++c) ids.push_back({tags.id(w.tags[first + c]), w.start_s});
    locator.locate(
        *current,
        w.vectors.middleCols(static_cast<Eigen::Index>(first), static_cast<Eigen::Index>(n)), ids,
        fixes);
    for (std::size_t c = 0; c < n; ++c) {
      out.estimates.push_back(
          to_estimate(fixes[c].location, w.start_s, std::string(ids[c].id), site));
      out.error_m.push_back(fixes[c].error_m);
      if (locator.revises_at_end()) all.push_back(fixes[c]);
    }
  }
  if (locator.revises_at_end()) {
    std::vector<TagTime> when;
    when.reserve(out.estimates.size());
    for (const auto& e : out.estimates) when.push_back({e.tag_id, e.window_start_s});
    locator.finish(when, all);
    for (std::size_t i = 0; i < all.size(); ++i) {
      out.estimates[i].position = all[i].location.position;
      out.error_m[i] = all[i].error_m;
    }
  }
  return out;
}

std::optional<double> fraction_within_estimate(const LocatedWindows& located,
                                               const TruthFile& truth,
                                               std::optional<double> window_s) {
  std::size_t with = 0, within = 0;
  for (std::size_t i = 0; i < located.estimates.size(); ++i) {
    if (!std::isfinite(located.error_m[i])) continue;
    const auto& e = located.estimates[i];
    const auto t = truth_for(truth, e.tag_id, e.window_start_s, window_s);
    if (!t) continue;
    ++with;
    if ((e.position - *t).norm() <= located.error_m[i]) ++within;
  }
  if (with == 0) return std::nullopt;
  return static_cast<double>(within) / static_cast<double>(with);
}

}  // namespace landmarc::algorithms
