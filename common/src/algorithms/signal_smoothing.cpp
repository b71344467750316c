// Per-reader exponential smoothing with the time constant chosen by
// predicting each tag's next raw readings (README: Algorithms).
#include "landmarc/algorithms/signal_smoothing.hpp"

#include <algorithm>
#include <cmath>

#include "landmarc/algorithms/virtual_references.hpp"

namespace landmarc::algorithms {
namespace {

constexpr double kScoreForget = 0.9;    // per window: the choice follows ~10 windows
constexpr double kRestartAfterS = 900;  // a tag unheard this long starts afresh

}  // namespace

const std::array<double, TagSmoother::kConstants> TagSmoother::kTimeConstants = {
    0, 1, 2, 4, 8, 15, 30, 60, 120, 240, 480, 960};

int TagSmoother::update(double t_s, const Eigen::Ref<const Eigen::VectorXd>& raw, double missing,
                        Eigen::Ref<Eigen::VectorXd> out) {
  const Eigen::Index n = raw.size();
  const double dt = t_s - t_s_;
  if (!started_ || level_.rows() != n || dt <= 0 || dt > kRestartAfterS) {
    started_ = true;
    t_s_ = t_s;
    level_ = raw.replicate(1, kConstants);
    last_heard_s_.resize(n);
    for (Eigen::Index i = 0; i < n; ++i) last_heard_s_[i] = raw[i] == missing ? -INFINITY : t_s;
    score_.fill(0.0);
    out = raw;
    return 0;
  }
  t_s_ = t_s;
  for (int j = 0; j < kConstants; ++j) {
    // How well this smoother, before seeing the window, predicted its raw
    // readings (the readers heard now that it had a value for).
    double sum = 0;
    int count = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (raw[i] == missing || level_(i, j) == missing) continue;
      const double e = raw[i] - level_(i, j);
      sum += e * e;
      ++count;
    }
    if (count > 0) score_[j] = kScoreForget * score_[j] + sum / count;
    const double tau = kTimeConstants[j];
    const double keep = tau > 0 ? std::exp(-dt / tau) : 0.0;
    for (Eigen::Index i = 0; i < n; ++i) {
      double& v = level_(i, j);
      if (raw[i] != missing) {
        v = v == missing ? raw[i] : keep * v + (1 - keep) * raw[i];
      } else if (t_s - last_heard_s_[i] > tau) {
        v = missing;  // unheard for longer than this smoother remembers
      }
    }
  }
  for (Eigen::Index i = 0; i < n; ++i)
    if (raw[i] != missing) last_heard_s_[i] = t_s;
  const int best =
      static_cast<int>(std::min_element(score_.begin(), score_.end()) - score_.begin());
  out = level_.col(best);
  return best;
}

SmoothedLocator::SmoothedLocator(std::string name, std::unique_ptr<Locator> fingerprint,
                                 const Site& site)
    : LayeredLocator(std::move(name), std::move(fingerprint)),
      missing_(site.missing_value),
      range_(physical_range(site.signal)) {}

void SmoothedLocator::locate(const Calibration& calibration,
                             const Eigen::Ref<const Eigen::MatrixXd>& s,
                             std::span<const TagTime> tags, std::span<Fix> out) {
  smoothed_.resize(s.rows(), s.cols());
  Eigen::VectorXd raw(s.rows());
  for (Eigen::Index c = 0; c < s.cols(); ++c) {
    raw = s.col(c);
    for (Eigen::Index i = 0; i < raw.size(); ++i)
      if (!range_.contains(raw[i])) raw[i] = missing_;
    const auto& tag = tags[static_cast<std::size_t>(c)];
    state_of(smoothers_, tag.id).update(tag.time_s, raw, missing_, smoothed_.col(c));
  }
  inner().locate(calibration, smoothed_, tags, out);
}

AlgorithmInfo vire_smooth_algorithm() {
  return {"vire-smooth",
          "each tag's readings smoothed per reader across windows (time constant chosen by "
          "predicting its next raw readings), then vire",
          "", [](const LocatorConfig& c) {
            return std::make_unique<SmoothedLocator>("vire-smooth", vire_algorithm().make(c),
                                                     *c.site);
          }};
}

}  // namespace landmarc::algorithms
