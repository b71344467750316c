// Signal smoothing across windows and the offline forward-backward smoother.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "landmarc/algorithms/offline_smoother.hpp"
#include "landmarc/algorithms/signal_smoothing.hpp"

namespace landmarc::algorithms {
namespace {

constexpr double kMissing = -110;

// A still tag's readings (noise only) get a long time constant and lose most
// of their noise; a tag walking away from the readers gets a shorter one.
TEST(SignalSmoothing, StillReadingsAreAveragedAndATrendIsFollowed) {
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 4);
  TagSmoother still, walking;
  Eigen::VectorXd raw(3), out(3);
  double raw_err = 0, out_err = 0, lag = 0;
  int still_choice = 0, walking_choice = 0;
  for (int i = 0; i < 300; ++i) {
    const double t = 2.0 * i;
    for (int r = 0; r < 3; ++r) raw[r] = -60 + noise(rng);
    still_choice = still.update(t, raw, kMissing, out);
    if (i >= 50) {
      raw_err += std::abs(raw[0] + 60);
      out_err += std::abs(out[0] + 60);
    }
    const double trend = -50 - 0.5 * i;  // 0.25 dB/s
    for (int r = 0; r < 3; ++r) raw[r] = trend + noise(rng);
    walking_choice = walking.update(t, raw, kMissing, out);
    if (i >= 50) lag += std::abs(out[0] - trend);
  }
  EXPECT_LT(out_err, 0.5 * raw_err);
  EXPECT_GT(TagSmoother::kTimeConstants[still_choice], TagSmoother::kTimeConstants[walking_choice]);
  EXPECT_LT(lag / 250, 4.0);  // follows the trend within about the noise
}

// A reader unheard for longer than the chosen memory counts as unheard; one
// heard again restarts from its new reading.
TEST(SignalSmoothing, AReaderUnheardForLongIsMissing) {
  TagSmoother s;
  Eigen::VectorXd raw(2), out(2);
  for (int i = 0; i < 20; ++i) {
    raw << -60, -70;
    s.update(2.0 * i, raw, kMissing, out);
  }
  raw << -60, kMissing;
  for (int i = 20; i < 1000; ++i) s.update(2.0 * i, raw, kMissing, out);
  EXPECT_EQ(out[1], kMissing);
  EXPECT_EQ(out[0], -60);
}

Fix fix_at(const Vec3& p, double error_m) {
  Fix f;
  f.location.count = 4;
  f.location.position = p;
  f.error_m = error_m;
  return f;
}

// Forward-backward over a noisy walk and over a still tag: both closer to
// the truth than the raw fixes.
TEST(OfflineSmoother, SmoothsAWalkAndAStillTag) {
  std::mt19937 rng(9);
  std::normal_distribution<double> noise(0, 0.6);
  std::vector<double> t;
  std::vector<Fix> walk, still;
  std::vector<Vec3> truth;
  for (int i = 0; i < 200; ++i) {
    t.push_back(2.0 * i);
    truth.emplace_back(0.5 * t.back(), 3 + std::sin(t.back() / 40), 0);
    walk.push_back(fix_at(truth.back() + Vec3(noise(rng), noise(rng), 0), 0.6 * 1.55));
    still.push_back(fix_at(Vec3(2 + noise(rng), 2 + noise(rng), 0), 0.6 * 1.55));
  }
  const auto raw_walk = walk, raw_still = still;
  smooth_track(t, walk);
  smooth_track(t, still);
  double raw_w = 0, smooth_w = 0, raw_s = 0, smooth_s = 0;
  for (std::size_t i = 0; i < t.size(); ++i) {
    raw_w += (raw_walk[i].location.position - truth[i]).norm();
    smooth_w += (walk[i].location.position - truth[i]).norm();
    raw_s += (raw_still[i].location.position - Vec3(2, 2, 0)).norm();
    smooth_s += (still[i].location.position - Vec3(2, 2, 0)).norm();
    EXPECT_TRUE(std::isfinite(walk[i].error_m) && walk[i].error_m > 0);
  }
  EXPECT_LT(smooth_w, 0.75 * raw_w);
  EXPECT_LT(smooth_s, 0.85 * raw_s);
}

TEST(OfflineSmoother, IsRegisteredAsOfflineOnly) {
  const auto* a = find_algorithm("offline-rts");
  ASSERT_NE(a, nullptr);
  EXPECT_TRUE(a->offline_only);
  EXPECT_FALSE(find_algorithm("recommended")->offline_only);
}

}  // namespace
}  // namespace landmarc::algorithms
