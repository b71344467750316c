// Per-tag transmit-offset compensation (README: Algorithms).
#include "landmarc/algorithms/transmit_offset.hpp"

#include <cmath>

#include "landmarc/algorithms/tracking_filter.hpp"
#include "landmarc/algorithms/virtual_references.hpp"

namespace landmarc::algorithms {

double TagOffset::offset(double t_s) {
  if (!(t_s - t_s_ <= kRestartAfterS) || t_s < t_s_) sum_ = windows_ = 0;
  t_s_ = t_s;
  return sum_ / (windows_ + kPriorWindows);
}

void TagOffset::learn(const Fix& fix, double used_offset) {
  if (fix.location.count == 0 || !std::isfinite(fix.signal_residual)) return;
  sum_ += fix.signal_residual + used_offset;
  windows_ += 1;
}

TransmitOffsetLocator::TransmitOffsetLocator(std::string name, std::unique_ptr<Locator> fingerprint,
                                             const Site& site)
    : LayeredLocator(std::move(name), std::move(fingerprint)),
      missing_(site.missing_value),
      range_(physical_range(site.signal)) {}

void TransmitOffsetLocator::locate(const Calibration& calibration,
                                   const Eigen::Ref<const Eigen::MatrixXd>& s,
                                   std::span<const TagTime> tags, std::span<Fix> out) {
  shifted_ = s;
  used_.resize(tags.size());
  for (Eigen::Index c = 0; c < s.cols(); ++c) {
    const auto u = static_cast<std::size_t>(c);
    used_[u] = state_of(offsets_, tags[u].id).offset(tags[u].time_s);
    if (used_[u] == 0) continue;
    for (Eigen::Index i = 0; i < s.rows(); ++i) {
      double& v = shifted_(i, c);
      // Unheard and out-of-range values stay as they are (the fingerprint
      // treats them as unheard); a shifted value stays in range.
      if (v != missing_ && range_.contains(v)) {
        const double shifted = v - used_[u];
        if (range_.contains(shifted)) v = shifted;
      }
    }
  }
  inner().locate(calibration, shifted_, tags, out);
  for (std::size_t c = 0; c < out.size(); ++c)
    state_of(offsets_, tags[c].id).learn(out[c], used_[c]);
}

AlgorithmInfo vire_offset_algorithm() {
  return {"vire-offset",
          "each tag's transmit offset learned over its earlier windows (residuals against the "
          "signal map) and subtracted, then vire",
          "", [](const LocatorConfig& c) {
            return std::make_unique<TransmitOffsetLocator>("vire-offset", vire_algorithm().make(c),
                                                           *c.site);
          }};
}

AlgorithmInfo vire_offset_kalman_algorithm() {
  return {"vire-offset-kalman", "vire-offset, then the tracking filter of vire-kalman", "",
          [](const LocatorConfig& c) {
            return std::make_unique<TrackedLocator>("vire-offset-kalman",
                                                    vire_offset_algorithm().make(c));
          }};
}

}  // namespace landmarc::algorithms
