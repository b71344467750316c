// Leave-one-out over reference tags through the algorithm seam: the generic
// way (one calibration per left-out reference) and the error figures built
// on it.
#include "landmarc/algorithms/locator_algorithm.hpp"

namespace landmarc::algorithms {

std::vector<Fix> Locator::leave_one_out(const ReferenceSet& refs) const {
  std::vector<Fix> out(refs.size());
  const auto m = static_cast<Eigen::Index>(refs.size());
  if (m < 2) return out;  // nothing to locate from: every count stays 0
  for (Eigen::Index left = 0; left < m; ++left) {
    ReferenceSet others;
    others.signals.resize(m - 1, refs.signals.cols());
    others.positions.resize(m - 1, 3);
    others.site_index.reserve(static_cast<std::size_t>(m - 1));
    Eigen::Index row = 0;
    for (Eigen::Index i = 0; i < m; ++i) {
      if (i == left) continue;
      others.signals.row(row) = refs.signals.row(i);
      others.positions.row(row) = refs.positions.row(i);
      others.site_index.push_back(refs.site_index[static_cast<std::size_t>(i)]);
      ++row;
    }
    const auto calibration = calibrate(std::move(others));
    const Eigen::VectorXd s = refs.signals.row(left).transpose();
    calibration->locate_batch(s, std::span<Fix>(&out[static_cast<std::size_t>(left)], 1));
  }
  return out;
}

ReferenceSet reference_set(const Site& site, const Eigen::Ref<const Eigen::MatrixXd>& theta,
                           std::span<const std::uint32_t> heard) {
  ReferenceSet refs;
  const auto m = static_cast<Eigen::Index>(heard.size());
  refs.signals = theta.leftCols(m).transpose();
  refs.positions.resize(m, 3);
  refs.site_index.assign(heard.begin(), heard.end());
  for (Eigen::Index i = 0; i < m; ++i)
    refs.positions.row(i) =
        site.reference_tags[heard[static_cast<std::size_t>(i)]].position->transpose();
  return refs;
}

std::vector<LeftOutFix> leave_one_out_errors(const Locator& algorithm, const ReferenceSet& refs) {
  const auto fixes = algorithm.leave_one_out(refs);
  std::vector<LeftOutFix> out;
  out.reserve(fixes.size());
  for (std::size_t i = 0; i < fixes.size(); ++i) {
    if (fixes[i].location.count == 0) continue;
    const Vec3 truth = refs.positions.row(static_cast<Eigen::Index>(i)).transpose();
    out.push_back({refs.site_index[i], fixes[i], (fixes[i].location.position - truth).norm()});
  }
  return out;
}

}  // namespace landmarc::algorithms
