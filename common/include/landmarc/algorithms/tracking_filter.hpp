#pragma once
// A causal tracking filter per tag over the fixes of a fingerprint algorithm:
// a bank of constant-velocity Kalman filters whose white acceleration spans
// a tag at rest (no velocity at all) to a briskly carried one; the one whose recent innovations
// are the most likely gives the estimate (multiple-model adaptive
// estimation, so the noise level is estimated without truth). The measurement
// noise of a fix comes from the fingerprint's own error estimate
// (leave-one-out over the reference tags); a fix whose innovation is beyond
// the 99.9 % gate is not used, and after three in a row the track restarts
// at the new fix. Fix errors are correlated along a walk (the map's bias
// changes only as the tag moves), which makes a walker's fixes look like a
// tag at rest to the innovations; a test of the last fixes' serial
// correlation tells a moving tag, and while it says so the models of a tag
// at rest are not chosen. Nothing here looks at ground truth.

#include <array>
#include <string>
#include <unordered_map>

#include <Eigen/Core>

#include "landmarc/algorithms/locator_algorithm.hpp"

namespace landmarc::algorithms {

struct TrackingParameters {
  double walking_accel_mps2 = 0.5;   // σ of a walking person's acceleration
  double still_drift_mps = 0.005;    // σ of a still tag's drift per √s
  double mean_sojourn_s = 30;        // mean time spent in one motion model
  double initial_speed_mps = 1.0;    // σ of the velocity of a new track
  double default_fix_sigma_m = 1.0;  // fix noise when the fingerprint has no estimate
  double gate_chi2 = 16.27;          // χ² (3 degrees of freedom) at 99.9 %
  int rejects_before_restart = 3;
  double restart_after_s = 900;  // a tag unheard this long starts a new track
};

class TagTrack {
 public:
  // Filters one fix at time t_s (causal); returns the filtered fix.
  Fix update(double t_s, const Fix& fix, const TrackingParameters& p);
  // Whether the last update's motion test found the tag moving.
  bool moving() const { return moving_; }

  // Fixes the motion test looks at, and its threshold: the ratio of the
  // mean squared step between consecutive fixes to twice their variance is
  // about 1 with sd 1/sqrt(2 n) for independent fixes around one spot
  // (x and y pooled); below 1 - 3.09 sd (99.9 %, one-sided) the tag moves.
  static constexpr int kMotionFixes = 20;

 private:
  static constexpr int kModels = 12;  // six accelerations x two fix-noise levels
  static const std::array<double, kModels> kAccelerations;

  struct Model {
    std::array<Eigen::Vector2d, 3> x;  // per axis: position, velocity
    // One for the three axes: they start alike and share the motion, its
    // noise and the fix's noise, so their covariances stay equal.
    Eigen::Matrix2d cov;
  };
  void restart(double t_s, const Vec3& at, double sigma, const TrackingParameters& p);
  int best_model() const;
  // Whether the tag's recent fixes are serially correlated beyond what fix
  // noise around a fixed spot gives (von Neumann's ratio test): the tag moves.
  bool moving_by_fixes(const Vec3& z);

  bool started_ = false;
  double t_s_ = 0;
  std::array<Model, kModels> models_;
  std::array<double, kModels> score_{};  // forgetful sum of innovation log-likelihoods
  int rejects_ = 0;
  std::array<Eigen::Vector2d, kMotionFixes> recent_{};  // ring of the last fixes
  int recent_count_ = 0;
  bool moving_ = false;
};

// Any fingerprint algorithm followed by the tracking filter.
class TrackedLocator final : public LayeredLocator {
 public:
  TrackedLocator(std::string name, std::unique_ptr<Locator> fingerprint,
                 TrackingParameters params = {});
  void locate(const Calibration& calibration, const Eigen::Ref<const Eigen::MatrixXd>& s,
              std::span<const TagTime> tags, std::span<Fix> out) override;

 private:
  TrackingParameters params_;
  PerTag<TagTrack> tracks_;
};

AlgorithmInfo vire_kalman_algorithm();
AlgorithmInfo recommended_algorithm();

}  // namespace landmarc::algorithms
