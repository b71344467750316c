#pragma once
// Lattice posterior: each reader's signal map interpolated onto a fine
// lattice (bilinear where the reference tags form a rectangular grid, a
// local thin-plate spline otherwise), and a tag's position the posterior
// mean over the lattice points near its LANDMARC estimate, under a Gaussian
// likelihood of its value at every reader that heard it. Where k-nearest
// averaging keeps a handful of candidates and throws the rest away, the
// posterior weighs every lattice point by how well it explains the vector,
// so a tag between two reference tags is placed between them. The noise
// level and the error estimate's scale are chosen per calibration by
// leave-one-out over the reference tags (README: Algorithms), never from
// tracking-tag truth.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <memory>
#include <vector>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::algorithms {

// What leave-one-out chose for one calibration.
struct PosteriorChoice {
  int subdivision = 1;        // lattice step = reference spacing / subdivision
  double sigma = 1;           // likelihood σ per reader, in the signal's units
  double residual_rms = 0;    // held-out references' values against the map made without them
  double loo_mean_m = NAN;    // mean leave-one-out error with `sigma`
  double error_scale = 1;     // error estimate = scale x the posterior's 70 % radius x misfit
  double typical_misfit = 0;  // median misfit of a held-out reference to the map (per reader)
};

class LatticePosteriorCalibration final : public Calibration {
 public:
  // `pool` (may be null, else outliving this) spreads locate_batch's tags
  // over its threads; each tag's answer is the same on any number.
  LatticePosteriorCalibration(ReferenceSet refs, const Site& site, int k,
                              WorkerPool* pool = nullptr);

  std::size_t reference_count() const override { return refs_.size(); }
  std::size_t memory_bytes() const override;
  std::size_t lattice_size() const { return static_cast<std::size_t>(map_.rows()); }
  const PosteriorChoice& choice() const { return choice_; }
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Fix> out) const override;

  // Lattice points within this many reference spacings of a tag's LANDMARC
  // estimate make up its posterior, live and in leave-one-out alike.
  static constexpr double kWindowSpacings = 2.5;

 private:
  void build_lattice();
  void build_index();
  void choose_by_leave_one_out();
  // Lattice rows within `radius` of `at`.
  void window(const Eigen::RowVector2d& at, double radius, std::vector<std::uint32_t>& out) const;
  Fix locate_one(const Eigen::Ref<const Eigen::VectorXd>& s, const Location& coarse) const;
  // At least 1: how much worse a vector fits the map than held-out
  // references typically did.
  double misfit_factor(const std::vector<double>& d2, std::size_t readers) const;

  ReferenceSet refs_;
  double missing_;
  ValueRange range_{};
  PosteriorChoice choice_;
  double spacing_ = 1;  // median distance between neighbouring reference tags
  double step_ = 1;     // lattice step
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> map_;  // points x readers
  Eigen::Matrix<double, Eigen::Dynamic, 3> pos_;                                // lattice points
  // Bucket index of the lattice: square cells of one spacing.
  Eigen::RowVector2d origin_ = Eigen::RowVector2d::Zero();
  std::size_t cells_x_ = 1, cells_y_ = 1;
  std::vector<std::uint32_t> cell_start_, cell_rows_;
  std::unique_ptr<LandmarcLocator> coarse_;
  int coarse_k_ = 8;
  WorkerPool* pool_ = nullptr;
};

AlgorithmInfo posterior_algorithm();
AlgorithmInfo posterior_kalman_algorithm();
AlgorithmInfo posterior_offset_kalman_algorithm();

}  // namespace landmarc::algorithms
