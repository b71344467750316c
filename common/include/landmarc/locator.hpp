#pragma once
// The LANDMARC locator (CONTRACT 5.4-5.6): Euclidean distance in signal space
// to every candidate reference tag, the k nearest (ties by site order), and
// the 1/E^2-weighted mean of their positions. Exact in IEEE double.

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <span>

#include "landmarc/signals.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc {

struct Location {
  Vec3 position = Vec3::Zero();
  int count = 0;  // neighbours used (k, or fewer when fewer candidates)
  std::array<std::uint32_t, kMaxK> neighbors{};  // reference tag site indices, nearest first
  std::array<double, kMaxK> distances{};         // E_j of each neighbour
};

class LandmarcLocator {
 public:
  // How the float pass finds each chunk's smallest screening value. Product:
  // a float matrix product per block of references, on any processor.
  // Best: where the build targets AVX-512, one fused kernel over references
  // stored in panels of 16 chunks, which never stores the products; else
  // Product. Both give the same answers; Product is there to compare them.
  enum class Screening { Best, Product };

  // refs.signals is candidates x readers. k is clamped to [1, kMaxK].
  LandmarcLocator(int k, ReferenceSet refs, Screening screening = Screening::Best);

  int k() const { return k_; }
  std::size_t reader_count() const { return static_cast<std::size_t>(refs_.signals.cols()); }
  std::size_t reference_count() const { return refs_.size(); }
  const ReferenceSet& references() const { return refs_; }
  // Heap bytes held: the references and the screening pass's copies.
  std::size_t memory_bytes() const {
    return refs_.memory_bytes() +
           sizeof(double) *
               static_cast<std::size_t>(centre_.size() + norm2_.size() + norm_.size()) +
           sizeof(float) * static_cast<std::size_t>(refs_f_.size() + norm2_f_.size());
  }

  // One tracking tag; s holds reader_count() values. No heap allocation.
  // With no candidates, count is 0 and position is undefined.
  Location locate(const Eigen::Ref<const Eigen::VectorXd>& s) const;

  // Many tracking tags (columns of s). Same answers as locate(), bit for bit.
  // On large sites it screens the references in float (|θ|² + |s|² - 2θ·s,
  // see Screening) under a rigorous rounding-error bound,
  // keeps each tag's smallest screening value per chunk of 16 references,
  // and gives the exact double sum only to the chunks that could hold one
  // of the k nearest, so the result stays exact.
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Location> out) const;

  // The same, the tags split over `pool`'s threads in groups (on this one
  // without a pool or with a pool of one); every tag takes the same path as
  // in the call above, so the answers are the same bits.
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Location> out,
                    WorkerPool* pool) const;

 private:
  bool screened(const Eigen::Ref<const Eigen::MatrixXd>& s) const;
  void locate_batch_direct(const Eigen::Ref<const Eigen::MatrixXd>& s,
                           std::span<Location> out) const;
  void locate_batch_screened(const Eigen::Ref<const Eigen::MatrixXd>& s,
                             std::span<Location> out) const;

  int k_;
  ReferenceSet refs_;
  // The screening pass works in float32 on signals centred on the
  // references' per-reader mean: distances do not change, the norms in
  // the error bound shrink, and a float GEMM has twice the lanes.
  Eigen::RowVectorXd centre_;  // mean θ per reader
  // θ_j - centre in float: rows in screening order, or 16 x (panels·16·n)
  // in panel order (see the constructor).
  Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic> refs_f_;
  Eigen::ArrayXd norm2_;     // |θ_j - centre|² per reference
  Eigen::ArrayXd norm_;      // |θ_j - centre|
  Eigen::ArrayXf norm2_f_;   // norm2_ in float, screening order, +inf past the last row
  double max_norm_ = 0;      // largest norm_
  bool screenable_ = false;  // finite signals within float's range
  bool panels_ = false;      // refs_f_ in panel order, for the fused kernel
};

}  // namespace landmarc
