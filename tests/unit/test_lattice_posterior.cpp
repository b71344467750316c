// The lattice posterior: its lattice, the noise level leave-one-out chooses,
// its answers against exact LANDMARC, unheard readers, and its error estimate.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cstring>
#include <random>

#include "landmarc/algorithms/lattice_posterior.hpp"
#include "landmarc/algorithms/virtual_references.hpp"
#include "landmarc/locator.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc::algorithms {
namespace {

// Reference tags at `points`, three readers outside them whose signal falls
// with the log of the distance, plus Gaussian noise of `noise_db`.
struct Field {
  Site site;
  ReferenceSet refs;
};

Eigen::VectorXd signal_at(const Vec3& p) {
  Eigen::VectorXd s(3);
  const Vec3 readers[3] = {{-1, -1, 0}, {5, -1, 0}, {2, 5, 0}};
  for (int i = 0; i < 3; ++i) s[i] = -40 - 25 * std::log10((p - readers[i]).norm());
  return s;
}

Field field(const std::vector<Vec3>& points, double noise_db, unsigned seed = 3) {
  Field f;
  f.site.name = "field";
  f.site.readers = {{"A", std::nullopt}, {"B", std::nullopt}, {"C", std::nullopt}};
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0, noise_db > 0 ? noise_db : 1);
  const auto m = static_cast<Eigen::Index>(points.size());
  f.refs.signals.resize(m, 3);
  f.refs.positions.resize(m, 3);
  for (Eigen::Index i = 0; i < m; ++i) {
    const Vec3& p = points[static_cast<std::size_t>(i)];
    f.site.reference_tags.push_back({fmt::format("R{}", i), p, {}, 0});
    Eigen::VectorXd s = signal_at(p);
    if (noise_db > 0)
      for (Eigen::Index r = 0; r < 3; ++r) s[r] += noise(rng);
    f.refs.signals.row(i) = s.transpose();
    f.refs.positions.row(i) = p.transpose();
    f.refs.site_index.push_back(static_cast<std::uint32_t>(i));
  }
  f.site.index();
  return f;
}

std::vector<Vec3> grid_points() {
  std::vector<Vec3> p;
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 5; ++x) p.emplace_back(x, y, 0);
  return p;
}

TEST(LatticePosterior, ALatticeOfQuarterStepsOnAGridAndBetterThanLandmarcOffIt) {
  const Field f = field(grid_points(), 0);
  LatticePosteriorCalibration posterior(f.refs, f.site, 4);
  EXPECT_EQ(posterior.choice().subdivision, 4);
  EXPECT_EQ(posterior.lattice_size(), 17u * 17u);
  LandmarcLocator exact(4, f.refs);
  double posterior_sum = 0, exact_sum = 0;
  for (double x = 0.3; x < 4; x += 0.45)
    for (double y = 0.2; y < 4; y += 0.55) {
      const Vec3 truth(x, y, 0);
      std::vector<Fix> fix(1);
      posterior.locate_batch(signal_at(truth), fix);
      posterior_sum += (fix[0].location.position - truth).norm();
      exact_sum += (exact.locate(signal_at(truth)).position - truth).norm();
      EXPECT_TRUE(std::isfinite(fix[0].error_m));
      EXPECT_GT(fix[0].error_m, 0);
      EXPECT_NEAR(fix[0].signal_residual, 0, 1.0);  // the map fits a noise-free tag
    }
  EXPECT_LT(posterior_sum, 0.5 * exact_sum) << "sigma " << posterior.choice().sigma;
}

// A calibration C spreading a batch over a pool gives one thread's bits.
template <typename C>
void expect_a_pooled_batch_bit_identical() {
  const Field f = field(grid_points(), 1.0);
  WorkerPool pool(2);
  C alone(f.refs, f.site, 4), pooled(f.refs, f.site, 4, &pool);
  // More tags than one run of the pool's work, and a glitch (out of range).
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> at(-0.5, 4.5);
  const Eigen::Index tags = 300;
  Eigen::MatrixXd s(3, tags);
  for (Eigen::Index c = 0; c < tags; ++c) s.col(c) = signal_at(Vec3(at(rng), at(rng), 0));
  s(1, 7) = 40;
  std::vector<Fix> one(static_cast<std::size_t>(tags)), two(one.size());
  alone.locate_batch(s, one);
  pooled.locate_batch(s, two);
  for (std::size_t c = 0; c < one.size(); ++c) {
    EXPECT_EQ(one[c].location.position, two[c].location.position) << c;
    EXPECT_EQ(one[c].location.count, two[c].location.count) << c;
    EXPECT_EQ(std::memcmp(&one[c].error_m, &two[c].error_m, sizeof(double)), 0) << c;
    EXPECT_EQ(std::memcmp(&one[c].signal_residual, &two[c].signal_residual, sizeof(double)), 0)
        << c;
  }
}

TEST(LatticePosterior, ABatchOnAPoolIsBitIdenticalToOneThread) {
  expect_a_pooled_batch_bit_identical<LatticePosteriorCalibration>();
}

TEST(VirtualReferences, ABatchOnAPoolIsBitIdenticalToOneThread) {
  expect_a_pooled_batch_bit_identical<VirtualReferenceCalibration>();
}

TEST(LatticePosterior, LeaveOneOutChoosesALargerSigmaForNoisierReferences) {
  const Field quiet = field(grid_points(), 0.3);
  const Field noisy = field(grid_points(), 4.0);
  LatticePosteriorCalibration a(quiet.refs, quiet.site, 4), b(noisy.refs, noisy.site, 4);
  EXPECT_LT(a.choice().residual_rms, b.choice().residual_rms);
  // The misfit of a held-out reference holds its own noise.
  EXPECT_GT(b.choice().residual_rms, 2.0);
  EXPECT_LT(a.choice().sigma, b.choice().sigma);
  EXPECT_TRUE(std::isfinite(b.choice().loo_mean_m));
}

TEST(LatticePosterior, OffAGridTheLatticeIsFilledBySplines) {
  std::vector<Vec3> points;
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> jitter(-0.2, 0.2);
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 5; ++x) points.emplace_back(x + jitter(rng), y + jitter(rng), 0);
  const Field f = field(points, 0);
  LatticePosteriorCalibration posterior(f.refs, f.site, 4);
  EXPECT_GT(posterior.lattice_size(), 4 * points.size());  // the references and the spline points
  LandmarcLocator exact(4, f.refs);
  double posterior_sum = 0, exact_sum = 0;
  for (double x = 0.5; x < 3.6; x += 0.5)
    for (double y = 0.5; y < 3.6; y += 0.5) {
      const Vec3 truth(x, y, 0);
      std::vector<Fix> fix(1);
      posterior.locate_batch(signal_at(truth), fix);
      posterior_sum += (fix[0].location.position - truth).norm();
      exact_sum += (exact.locate(signal_at(truth)).position - truth).norm();
    }
  EXPECT_LT(posterior_sum, 0.7 * exact_sum);
}

TEST(LatticePosterior, AReaderTheTagWasNotHeardByIsLeftOut) {
  Field f = field(grid_points(), 0);
  f.site.missing_value = -110;
  LatticePosteriorCalibration posterior(f.refs, f.site, 4);
  const Vec3 truth(1.6, 2.3, 0);
  Eigen::VectorXd s = signal_at(truth);
  std::vector<Fix> all(1), two(1), out_of_range(1);
  posterior.locate_batch(s, all);
  s[2] = -110;  // reader C did not hear it
  posterior.locate_batch(s, two);
  s[2] = 400;  // beyond any RSSI: treated as unheard
  posterior.locate_batch(s, out_of_range);
  EXPECT_LT((all[0].location.position - truth).norm(), 0.2);
  // Two readers still place it near the truth; taking -110 dB as a reading
  // would have pulled it far from reader C.
  EXPECT_LT((two[0].location.position - truth).norm(), 1.0);
  EXPECT_EQ(two[0].location.position, out_of_range[0].location.position);
}

TEST(LatticePosterior, TheErrorEstimateCoversMostTagsOfTheReferencesNoise) {
  const Field f = field(grid_points(), 3.0, 5);
  LatticePosteriorCalibration posterior(f.refs, f.site, 4);
  std::mt19937 rng(21);
  std::uniform_real_distribution<double> where(0.2, 3.8);
  std::normal_distribution<double> noise(0, 3.0);
  int inside = 0, total = 0;
  for (int i = 0; i < 400; ++i) {
    const Vec3 truth(where(rng), where(rng), 0);
    Eigen::VectorXd s = signal_at(truth);
    for (Eigen::Index r = 0; r < 3; ++r) s[r] += noise(rng);
    std::vector<Fix> fix(1);
    posterior.locate_batch(s, fix);
    inside += (fix[0].location.position - truth).norm() <= fix[0].error_m;
    ++total;
  }
  const double covered = static_cast<double>(inside) / total;
  EXPECT_GT(covered, 0.5);
  EXPECT_LT(covered, 0.95);
}

TEST(LatticePosterior, RegisteredWithItsFilteredForms) {
  const Field f = field(grid_points(), 0);
  EXPECT_EQ(make_locator("posterior", {4, &f.site})->name(), "posterior");
  EXPECT_EQ(make_locator("posterior-kalman", {4, &f.site})->name(), "posterior-kalman");
  EXPECT_EQ(make_locator("posterior-offset-kalman", {4, &f.site})->name(),
            "posterior-offset-kalman");
}

}  // namespace
}  // namespace landmarc::algorithms
