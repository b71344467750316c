#pragma once
// Per-tag transmit-offset compensation before a fingerprint algorithm. Two
// tags at one spot differ by a constant number of dB at every reader (their
// transmit power, antenna and battery differ), which LANDMARC reads as a
// different spot. A tag's offset is learned over its own track without
// truth: each window's fix leaves a residual (the tag's values minus the
// signal map at the fix, averaged over the readers that heard it), and the
// offset is the mean of those residuals over the tag's earlier windows,
// shrunk towards zero while it rests on few of them. The vector handed on is
// the tag's values minus that offset. A tag's first window is located
// uncompensated, so a run of one window per tag is the inner algorithm's
// answer bit for bit. Causal: a window's offset uses only earlier windows.

#include <cmath>
#include <string>
#include <vector>

#include <Eigen/Core>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::algorithms {

class TagOffset {
 public:
  // The offset to subtract from the tag's heard values at t_s.
  double offset(double t_s);
  // The window's fix, located with offset() subtracted.
  void learn(const Fix& fix, double used_offset);

  // Prior weight of an offset of zero, in windows: the learned offset is
  // sum / (windows + kPriorWindows).
  static constexpr double kPriorWindows = 4;
  static constexpr double kRestartAfterS = 900;  // a tag unheard this long starts afresh

 private:
  double sum_ = 0;  // residuals, each with its window's offset added back
  double windows_ = 0;
  double t_s_ = -INFINITY;
};

class TransmitOffsetLocator final : public LayeredLocator {
 public:
  TransmitOffsetLocator(std::string name, std::unique_ptr<Locator> fingerprint, const Site& site);
  void locate(const Calibration& calibration, const Eigen::Ref<const Eigen::MatrixXd>& s,
              std::span<const TagTime> tags, std::span<Fix> out) override;

 private:
  double missing_;
  ValueRange range_{};
  PerTag<TagOffset> offsets_;
  Eigen::MatrixXd shifted_;
  std::vector<double> used_;
};

AlgorithmInfo vire_offset_algorithm();
AlgorithmInfo vire_offset_kalman_algorithm();

}  // namespace landmarc::algorithms
