// Forward-backward (Rauch-Tung-Striebel) smoothing of each tag's fixes.
#include "landmarc/algorithms/offline_smoother.hpp"

#include <Eigen/Dense>
#include <array>
#include <cmath>
#include <map>
#include <string>

#include "landmarc/algorithms/virtual_references.hpp"

namespace landmarc::algorithms {
namespace {

constexpr double kRadiusPerSigma = 1.5518;  // 70 % radius of a 2-D Gaussian, per σ
constexpr double kWalkingAccel = 0.5;       // σ of a walking person's acceleration, m/s²
constexpr double kInitialSpeed = 1.0;       // σ of a track's first velocity, m/s
constexpr double kDefaultSigma = 1.0;       // fix noise when a fix has no estimate, m
constexpr double kGate = 13.8;              // χ² (2 degrees of freedom) at 99.9 %
constexpr double kNewTrackAfterS = 900;     // a gap this long starts a new track
using Mat2 = Eigen::Matrix2d;
using Vec2 = Eigen::Vector2d;

struct Pass {
  // Per fix and axis (x, y, z): filtered and predicted state and covariance.
  std::vector<std::array<Vec2, 3>> xf, xp;
  std::vector<std::array<Mat2, 3>> pf, pp;
};

double sigma_of(const Fix& f) {
  return std::isfinite(f.error_m) && f.error_m > 0 ? f.error_m / kRadiusPerSigma : kDefaultSigma;
}

Mat2 transition(double dt) { return (Mat2() << 1, dt, 0, 1).finished(); }

Mat2 process_noise(double dt, double accel) {
  const double qa = accel * accel;
  return (Mat2() << qa * dt * dt * dt * dt / 4, qa * dt * dt * dt / 2, qa * dt * dt * dt / 2,
          qa * dt * dt)
      .finished();
}

Pass forward(std::span<const double> t, std::span<const Fix> z, double accel) {
  const std::size_t n = z.size();
  Pass p;
  p.xf.resize(n);
  p.xp.resize(n);
  p.pf.resize(n);
  p.pp.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double r = sigma_of(z[i]) * sigma_of(z[i]);
    const Vec3& m = z[i].location.position;
    if (i == 0) {
      for (int a = 0; a < 3; ++a) {
        p.xp[i][a] = Vec2(m[a], 0);
        p.pp[i][a] = Vec2(r, kInitialSpeed * kInitialSpeed).asDiagonal();
        p.xf[i][a] = p.xp[i][a];
        p.pf[i][a] = p.pp[i][a];
      }
      continue;
    }
    const double dt = t[i] - t[i - 1];
    const Mat2 f = transition(dt), q = process_noise(dt, accel);
    double d2 = 0;
    std::array<double, 3> nu{}, s{};
    for (int a = 0; a < 3; ++a) {
      p.xp[i][a] = f * p.xf[i - 1][a];
      p.pp[i][a] = f * p.pf[i - 1][a] * f.transpose() + q;
      s[a] = p.pp[i][a](0, 0) + r;
      nu[a] = m[a] - p.xp[i][a][0];
      if (a < 2) d2 += nu[a] * nu[a] / s[a];
    }
    const bool outlier = d2 > kGate;
    for (int a = 0; a < 3; ++a) {
      if (outlier) {
        p.xf[i][a] = p.xp[i][a];
        p.pf[i][a] = p.pp[i][a];
        continue;
      }
      const Vec2 gain = p.pp[i][a].col(0) / s[a];
      p.xf[i][a] = p.xp[i][a] + gain * nu[a];
      p.pf[i][a] = p.pp[i][a] - gain * p.pp[i][a].row(0);
    }
  }
  return p;
}

void smooth_segment(std::span<const double> t, std::span<Fix> fixes) {
  if (fixes.size() < 2) return;
  const Pass best = forward(t, fixes, kWalkingAccel);
  const std::size_t n = fixes.size();
  std::array<Vec2, 3> xs = best.xf[n - 1];
  std::array<Mat2, 3> ps = best.pf[n - 1];
  auto write = [&](std::size_t i) {
    for (int a = 0; a < 3; ++a) fixes[i].location.position[a] = xs[a][0];
    const double var = (ps[0](0, 0) + ps[1](0, 0)) / 2;
    const double own = std::isfinite(fixes[i].error_m) ? fixes[i].error_m : 0.0;
    // The smoother's covariance knows the noise averaged away, not the
    // fingerprint's bias at the spot: at least a third of the fix's own.
    fixes[i].error_m = std::max(kRadiusPerSigma * std::sqrt(var), own / 3);
  };
  write(n - 1);
  for (std::size_t i = n - 1; i-- > 0;) {
    const Mat2 f = transition(t[i + 1] - t[i]);
    for (int a = 0; a < 3; ++a) {
      const Mat2 c = best.pf[i][a] * f.transpose() *
                     best.pp[i + 1][a].completeOrthogonalDecomposition().pseudoInverse();
      xs[a] = best.xf[i][a] + c * (xs[a] - best.xp[i + 1][a]);
      ps[a] = best.pf[i][a] + c * (ps[a] - best.pp[i + 1][a]) * c.transpose();
    }
    write(i);
  }
}

class OfflineSmoother final : public LayeredLocator {
 public:
  explicit OfflineSmoother(std::unique_ptr<Locator> fingerprint)
      : LayeredLocator("offline-rts", std::move(fingerprint)) {}
  void locate(const Calibration& calibration, const Eigen::Ref<const Eigen::MatrixXd>& s,
              std::span<const TagTime> tags, std::span<Fix> out) override {
    inner().locate(calibration, s, tags, out);
  }
  bool revises_at_end() const override { return true; }
  void finish(std::span<const TagTime> tags, std::span<Fix> fixes) override {
    std::map<std::string_view, std::vector<std::size_t>> by_tag;
    for (std::size_t i = 0; i < tags.size(); ++i)
      if (fixes[i].location.count > 0) by_tag[tags[i].id].push_back(i);
    std::vector<double> t;
    std::vector<Fix> f;
    for (const auto& [id, rows] : by_tag) {
      // Windows come in time order, so each tag's rows ascend in time; a long
      // gap starts a new track.
      std::size_t begin = 0;
      while (begin < rows.size()) {
        std::size_t end = begin + 1;
        while (end < rows.size() &&
               tags[rows[end]].time_s - tags[rows[end - 1]].time_s <= kNewTrackAfterS &&
               tags[rows[end]].time_s > tags[rows[end - 1]].time_s)
          ++end;
        t.clear();
        f.clear();
        for (std::size_t r = begin; r < end; ++r) {
          t.push_back(tags[rows[r]].time_s);
          f.push_back(fixes[rows[r]]);
        }
        smooth_track(t, f);
        for (std::size_t r = begin; r < end; ++r) fixes[rows[r]] = f[r - begin];
        begin = end;
      }
    }
  }
};

}  // namespace

void smooth_track(std::span<const double> times_s, std::span<Fix> fixes) {
  smooth_segment(times_s, fixes);
}

AlgorithmInfo offline_smoother_algorithm() {
  return {"offline-rts",
          "offline only: vire, then a forward-backward (Rauch-Tung-Striebel) smoother per "
          "tag over the whole run",
          "",
          [](const LocatorConfig& c) {
            return std::make_unique<OfflineSmoother>(vire_algorithm().make(c));
          },
          true};
}

}  // namespace landmarc::algorithms
