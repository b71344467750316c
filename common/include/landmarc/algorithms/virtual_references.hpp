#pragma once
// Virtual reference tags (after VIRE, Zhao et al. 2007): each reader's signal
// map is interpolated between the real reference tags onto a finer lattice,
// bilinearly where the references form a rectangular grid and with a local
// thin-plate spline where they do not, and a tag is located against real
// plus virtual references. The lattice step, the number of neighbours and
// whether readers the tag was not heard by count in its distances are all
// chosen per calibration by leave-one-out over the reference tags (README:
// Algorithms), never from tracking-tag truth.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/input_limits.hpp"

namespace landmarc::algorithms {

// What leave-one-out chose for one calibration.
struct VirtualChoice {
  int subdivision = 1;          // virtual lattice step = reference spacing / subdivision
  int neighbors = 4;            // nearest (real or virtual) references averaged
  bool skip_unheard = true;     // readers the tag was not heard by left out of E
  int weight_power = 2;         // weights 1/E^power (2: LANDMARC's; 0: plain mean)
  double loo_mean_m = 0;        // mean leave-one-out error with this choice
  double error_scale = 1;       // error estimate = scale x neighbours' leave-one-out error
  double typical_residual = 0;  // median signal distance of a held-out tag to the map
};

class VirtualReferenceCalibration final : public Calibration {
 public:
  // `pool` (may be null, must outlive this) spreads a batch's tags.
  VirtualReferenceCalibration(ReferenceSet refs, const Site& site, int k,
                              WorkerPool* pool = nullptr);

  std::size_t reference_count() const override { return refs_.size(); }
  std::size_t memory_bytes() const override;
  std::size_t virtual_count() const {
    return static_cast<std::size_t>(dense_.rows()) - refs_.size();
  }
  const VirtualChoice& choice() const { return choice_; }
  // Strongest readers of a tag whose references the coarse search scans (0: all).
  int prune_readers() const { return prune_readers_; }
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Fix> out) const override;

 private:
  void build_lattice(int subdivision);
  void choose_by_leave_one_out();
  Fix locate_one(const Eigen::Ref<const Eigen::VectorXd>& s, const Location& coarse) const;
  // Mean leave-one-out error of the held-out references nearest to `at`.
  double predicted_error(const Eigen::RowVector2d& at, std::optional<std::uint32_t> skip) const;
  std::uint32_t row_of(std::uint32_t site_index) const;
  // Fix::signal_residual of query q (out-of-range values already missing).
  double signal_residual(const Eigen::Ref<const Eigen::VectorXd>& q, const Location& coarse) const;
  // Large sites: the coarse search looks only at the references whose
  // strongest reader is one of the tag's `prune_readers_` strongest.
  void choose_pruning();
  Location coarse_pruned(const Eigen::Ref<const Eigen::VectorXd>& s) const;

  ReferenceSet refs_;
  double missing_;
  ValueRange range_{};
  WorkerPool* pool_ = nullptr;
  VirtualChoice choice_;
  Eigen::MatrixXd dense_;                               // real rows first, then virtual
  Eigen::Matrix<double, Eigen::Dynamic, 3> dense_pos_;  // positions of dense_ rows
  std::vector<std::vector<std::uint32_t>> owned_;       // real row -> its virtual rows
  std::vector<double> loo_error_;                       // per real row, NaN if not held out
  std::vector<std::uint32_t> held_;                     // real rows held out
  std::unique_ptr<LandmarcLocator> coarse_;             // screens the real references
  int coarse_k_ = 8;
  double reach_ = INFINITY;  // virtual candidates lie this close to the coarse estimate
  std::vector<std::vector<std::uint32_t>> by_strongest_;  // reader -> reference rows
  int prune_readers_ = 0;                                 // 0: no pruning
  // refs_.signals in bucket order: by_strongest_[b][p] is row bucket_start_[b] + p
  Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rows_;
  std::vector<std::size_t> bucket_start_;
};

AlgorithmInfo vire_algorithm();

}  // namespace landmarc::algorithms
