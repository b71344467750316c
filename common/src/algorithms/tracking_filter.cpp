// Interacting-multiple-model tracking filter over fingerprint fixes.
#include "landmarc/algorithms/tracking_filter.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numbers>

#include "landmarc/algorithms/virtual_references.hpp"

namespace landmarc::algorithms {
namespace {

// A 2-D Gaussian's radius holding 70 % of its mass is 1.55 σ; the error
// estimates of the fingerprint and of the filter use that coverage.
constexpr double kRadiusPerSigma = 1.5518;

}  // namespace

// Models at or below this fraction of a walker's acceleration are a tag at
// rest or drifting, which a moving tag is not.
constexpr double kStillAcceleration = 0.02;

// Accelerations of the model bank, as fractions of a walking person's: from
// a tag at rest (no acceleration at all: the filter fits its position over
// all its fixes) to one carried briskly.
const std::array<double, TagTrack::kModels> TagTrack::kAccelerations = {
    0.0, 0.02, 0.1, 0.3, 1.0, 2.0, 0.0, 0.02, 0.1, 0.3, 1.0, 2.0};

void TagTrack::restart(double t_s, const Vec3& at, double sigma, const TrackingParameters& p) {
  started_ = true;
  t_s_ = t_s;
  rejects_ = 0;
  score_.fill(0.0);
  for (int j = 0; j < kModels; ++j) {
    // The models without acceleration are a tag at rest: no velocity at all.
    const double v = kAccelerations[j] > 0 ? p.initial_speed_mps : 0.0;
    for (int a = 0; a < 3; ++a) models_[j].x[a] = Eigen::Vector2d(at[a], 0);
    models_[j].cov = Eigen::Vector2d(sigma * sigma, v * v).asDiagonal();
  }
}

Fix TagTrack::update(double t_s, const Fix& fix, const TrackingParameters& p) {
  Fix out = fix;
  if (fix.location.count == 0) return out;
  const Vec3 z = fix.location.position;
  const double sigma = std::isfinite(fix.error_m) && fix.error_m > 0 ? fix.error_m / kRadiusPerSigma
                                                                     : p.default_fix_sigma_m;
  const double dt = t_s - t_s_;
  if (!started_ || dt < 0 || dt > p.restart_after_s) {
    // A new track; a jump's restart (below) keeps the motion test's fixes,
    // which say whether the tag moves better than none.
    recent_count_ = 0;
    moving_ = false;
    restart(t_s, z, sigma, p);
    out.error_m = kRadiusPerSigma * sigma;
    return out;
  }
  // Every model predicts and updates on its own; the innovation likelihood,
  // forgotten with time constant mean_sojourn_s, says which fits the tag now.
  // The second half of the bank takes the fixes as four times less noisy
  // than their estimate says: the innovations decide which is right.
  const double r_full = sigma * sigma;
  const double forget = std::exp(-dt / p.mean_sojourn_s);
  std::array<Model, kModels> predicted, updated;
  std::array<double, kModels> d2{}, log_like{};
  for (int j = 0; j < kModels; ++j) {
    const double r = j < kModels / 2 ? r_full : r_full / 4;
    const double qa =
        kAccelerations[j] * kAccelerations[j] * p.walking_accel_mps2 * p.walking_accel_mps2;
    Eigen::Matrix2d f, q;
    f << 1, dt, 0, 1;
    q << qa * dt * dt * dt * dt / 4, qa * dt * dt * dt / 2, qa * dt * dt * dt / 2, qa * dt * dt;
    const Eigen::Matrix2d cov = f * models_[j].cov * f.transpose() + q;
    const double s = cov(0, 0) + r;
    const Eigen::Vector2d gain = cov.col(0) / s;
    predicted[j].cov = cov;
    updated[j].cov = cov - gain * cov.row(0);
    double log_det = 0;
    for (int a = 0; a < 3; ++a) {
      const Eigen::Vector2d x = f * models_[j].x[a];
      predicted[j].x[a] = x;
      const double nu = z[a] - x[0];
      updated[j].x[a] = x + gain * nu;
      d2[j] += nu * nu / s;
      log_det += std::log(s);
    }
    log_like[j] = -0.5 * (d2[j] + log_det);
  }
  t_s_ = t_s;
  moving_ = moving_by_fixes(z);
  // An outlier is a fix that no model of the bank explains (correlated fix
  // errors put many a walker's fix beyond the gate of the model chosen, and
  // gating those left the track behind): predict only; a run of them is a
  // jump, and the track restarts there.
  double least_d2 = d2[0];
  for (int j = 1; j < kModels; ++j) least_d2 = std::min(least_d2, d2[j]);
  if (least_d2 > p.gate_chi2) {
    if (++rejects_ >= p.rejects_before_restart) {
      restart(t_s, z, sigma, p);
      out.error_m = kRadiusPerSigma * sigma;
      return out;
    }
    models_ = predicted;
  } else {
    rejects_ = 0;
    models_ = updated;
    for (int j = 0; j < kModels; ++j) score_[j] = forget * score_[j] + log_like[j];
  }
  const Model& m = models_[best_model()];
  for (int a = 0; a < 3; ++a) out.location.position[a] = m.x[a][0];
  const double var = m.cov(0, 0);
  // The filter's covariance knows the noise it averaged away, not the
  // fingerprint's bias at this spot: the estimate is the larger of the two.
  out.error_m =
      std::max(kRadiusPerSigma * std::sqrt(var), std::isfinite(fix.error_m) ? fix.error_m : 0.0);
  return out;
}

int TagTrack::best_model() const {
  // A moving tag is not explained by the models of a tag at rest or drifting.
  int best = -1;
  for (int j = 0; j < kModels; ++j) {
    if (moving_ && kAccelerations[j] <= kStillAcceleration) continue;
    if (best < 0 || score_[j] > score_[best]) best = j;
  }
  return best;
}

bool TagTrack::moving_by_fixes(const Vec3& z) {
  recent_[static_cast<std::size_t>(recent_count_ % kMotionFixes)] = z.head<2>();
  ++recent_count_;
  if (recent_count_ < kMotionFixes) return false;
  Eigen::Vector2d mean = Eigen::Vector2d::Zero();
  for (const auto& r : recent_) mean += r;
  mean /= kMotionFixes;
  double spread = 0, steps = 0;
  for (int i = 0; i < kMotionFixes; ++i) {
    // Oldest first: the ring's next slot holds the oldest fix.
    const auto& a = recent_[static_cast<std::size_t>((recent_count_ + i) % kMotionFixes)];
    spread += (a - mean).squaredNorm();
    if (i > 0)
      steps += (a - recent_[static_cast<std::size_t>((recent_count_ + i - 1) % kMotionFixes)])
                   .squaredNorm();
  }
  if (spread <= 0) return false;
  const double ratio = (steps / (kMotionFixes - 1)) / (2 * spread / kMotionFixes);
  const double sd = 1 / std::sqrt(2.0 * kMotionFixes);
  return ratio < 1 - 3.09 * sd;
}

TrackedLocator::TrackedLocator(std::string name, std::unique_ptr<Locator> fingerprint,
                               TrackingParameters params)
    : LayeredLocator(std::move(name), std::move(fingerprint)), params_(params) {}

void TrackedLocator::locate(const Calibration& calibration,
                            const Eigen::Ref<const Eigen::MatrixXd>& s,
                            std::span<const TagTime> tags, std::span<Fix> out) {
  inner().locate(calibration, s, tags, out);
  for (std::size_t c = 0; c < out.size(); ++c) {
    out[c] = state_of(tracks_, tags[c].id).update(tags[c].time_s, out[c], params_);
  }
}

AlgorithmInfo vire_kalman_algorithm() {
  return {"vire-kalman",
          "vire, then a causal per-tag tracking filter (still / walking models, gated)", "",
          [](const LocatorConfig& c) {
            return std::make_unique<TrackedLocator>("vire-kalman", vire_algorithm().make(c));
          }};
}

AlgorithmInfo recommended_algorithm() {
  return {"recommended",
          "the combination recommended for live use: posterior-offset-kalman",
          "posterior-offset-kalman",
          {}};
}

}  // namespace landmarc::algorithms
