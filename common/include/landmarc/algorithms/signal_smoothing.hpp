#pragma once
// Per-reader exponential smoothing of each tracking tag's signal vector
// across windows, before any fingerprint algorithm. The time constant is
// chosen per tag without truth: a bank of smoothers, from none to 17 min,
// each predicts the tag's next raw vector; the one whose recent predictions
// of the readers heard were the closest smooths the vector handed on. A
// still tag thus averages many windows; a walking one keeps the constant at
// which lag costs as much as noise. Causal: a window's vector uses only its
// own and earlier windows.

#include <array>
#include <string>
#include <unordered_map>

#include <Eigen/Core>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::algorithms {

class TagSmoother {
 public:
  static constexpr int kConstants = 12;
  // Time constants of the bank, seconds (0: the raw vector).
  static const std::array<double, kConstants> kTimeConstants;
  // Smooths raw (one value per reader; `missing` where unheard) at t_s into
  // out, in place of the raw vector; returns the chosen constant's index.
  int update(double t_s, const Eigen::Ref<const Eigen::VectorXd>& raw, double missing,
             Eigen::Ref<Eigen::VectorXd> out);

 private:
  bool started_ = false;
  double t_s_ = 0;
  Eigen::MatrixXd level_;                   // readers x constants: each smoother's value
  Eigen::VectorXd last_heard_s_;            // per reader, time it was last heard
  std::array<double, kConstants> score_{};  // forgetful mean squared prediction error
};

// Any fingerprint algorithm fed with smoothed vectors.
class SmoothedLocator final : public LayeredLocator {
 public:
  SmoothedLocator(std::string name, std::unique_ptr<Locator> fingerprint, const Site& site);
  void locate(const Calibration& calibration, const Eigen::Ref<const Eigen::MatrixXd>& s,
              std::span<const TagTime> tags, std::span<Fix> out) override;

 private:
  double missing_;
  ValueRange range_{};
  PerTag<TagSmoother> smoothers_;
  Eigen::MatrixXd smoothed_;
};

AlgorithmInfo vire_smooth_algorithm();

}  // namespace landmarc::algorithms
