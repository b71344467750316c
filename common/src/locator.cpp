#include "landmarc/locator.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace landmarc {
namespace {

// Reference rows handled per block: the block's signal rows (block x readers
// doubles) stay in L1/L2 while every tag of a batch is compared with them.
constexpr Eigen::Index kBlock = 256;

using BlockArray = Eigen::Array<double, Eigen::Dynamic, 1, 0, kBlock, 1>;

// Reference rows per screening product: a block's float rows and its
// products with a group of tags stay in L2.
constexpr Eigen::Index kScreenBlock = 1024;
// References per chunk: each tag keeps its smallest screening value per
// chunk, and the chunks that can hold one of its k nearest get the exact sum.
constexpr Eigen::Index kChunk = 16;
static_assert(kScreenBlock % kChunk == 0);
// Signal vectors (centred) this long or longer, or not finite, skip the
// float pass: their squares would leave float's range.
constexpr double kScreenedNorm = 1e15;

// The k best (E, candidate row) so far, ordered by E then by row. Rows arrive
// in ascending order, so a newcomer with an equal E ranks after the others.
class NearestK {
 public:
  explicit NearestK(int k) : k_(k) {}

  // Squared distance above which a newcomer cannot enter.
  double bound() const { return count_ < k_ ? INFINITY : worst_d2_; }

  void offer(double d2, std::uint32_t row) {
    if (count_ == k_ && d2 >= worst_d2_) return;  // equal d2 => equal E, later row loses
    const double e = std::sqrt(d2);
    int pos = count_ < k_ ? count_ : k_ - 1;
    // Shift worse entries (strictly larger E) down; the last one falls off when full.
    while (pos > 0 && e_[pos - 1] > e) {
      e_[pos] = e_[pos - 1];
      d2_[pos] = d2_[pos - 1];
      row_[pos] = row_[pos - 1];
      --pos;
    }
    e_[pos] = e;
    d2_[pos] = d2;
    row_[pos] = row;
    if (count_ < k_) ++count_;
    worst_d2_ = d2_[count_ - 1];
  }

  void finish(const ReferenceSet& refs, Location& out) const {
    out.count = count_;
    int zeros = 0;
    for (int i = 0; i < count_; ++i) {
      out.neighbors[i] = refs.site_index[row_[i]];
      out.distances[i] = e_[i];
      if (e_[i] == 0.0) ++zeros;
    }
    Vec3 p = Vec3::Zero();
    if (zeros > 0) {
      // An exact signal match: the plain mean of the exact matches (CONTRACT 5.6).
      for (int i = 0; i < zeros; ++i) p += refs.positions.row(row_[i]).transpose();
      p /= zeros;
    } else if (count_ > 0) {
      double w[kMaxK];
      double total = 0;
      for (int i = 0; i < count_; ++i) total += w[i] = 1.0 / (e_[i] * e_[i]);
      for (int i = 0; i < count_; ++i)
        p += (w[i] / total) * refs.positions.row(row_[i]).transpose();
    }
    out.position = p;
  }

 private:
  int k_;
  int count_ = 0;
  double worst_d2_ = INFINITY;
  double e_[kMaxK];
  double d2_[kMaxK];
  std::uint32_t row_[kMaxK];
};

// d2[b] = sum_i (signals(begin + b, i) - s_i)^2, summed in reader order.
inline void block_distances(const Eigen::MatrixXd& signals, Eigen::Index begin, Eigen::Index len,
                            const double* s, BlockArray& d2) {
  d2 = (signals.col(0).segment(begin, len).array() - s[0]).square();
  for (Eigen::Index i = 1; i < signals.cols(); ++i)
    d2 += (signals.col(i).segment(begin, len).array() - s[i]).square();
}

// One whole chunk's distances: the same operations as block_distances, in
// the same order, element by element (so the same bits), with the sums
// held in registers instead of a memory round trip per reader.
using ChunkArray = Eigen::Array<double, kChunk, 1>;
inline void chunk_distances(const Eigen::MatrixXd& signals, Eigen::Index begin, const double* s,
                            ChunkArray& d2) {
  d2 = (signals.col(0).segment<kChunk>(begin).array() - s[0]).square();
  for (Eigen::Index i = 1; i < signals.cols(); ++i)
    d2 += (signals.col(i).segment<kChunk>(begin).array() - s[i]).square();
}

template <class Distances>
inline void offer_block(const Distances& d2, Eigen::Index begin, NearestK& best) {
  for (Eigen::Index b = 0; b < d2.size(); ++b)
    if (d2[b] < best.bound()) best.offer(d2[b], static_cast<std::uint32_t>(begin + b));
}

#if defined(__AVX512F__)
// Tags per register tile of the fused kernel, and chunk members per pass:
// 16 accumulators, 8 member loads and 2 broadcasts per reader; the fastest
// of the shapes measured (members x tags: 4x4, 8x2, 2x8, 16x1, 4x2, 8x1).
constexpr Eigen::Index kPanelTags = 2;
constexpr int kPanelMembers = 8;

// For `panels` panels of 16 chunks (lane L of panel p is chunk 16p + L) and
// tags t < tags (a multiple of kPanelTags): minima[t·stride + 16p + L] =
// min over the chunk's members j of norm2 + Σ_r θ'_r·(-2 s'_r), accumulated
// in float with one rounding per reader (any order meets the bound of
// locate_batch_screened). The products never leave the registers.
void panel_minima(const float* refs, const float* norm2, Eigen::Index n, Eigen::Index panels,
                  const float* neg2s, Eigen::Index tags, float* minima, Eigen::Index stride) {
  for (Eigen::Index p = 0; p < panels; ++p) {
    const float* panel = refs + p * kChunk * n * 16;
    const float* panel_norm2 = norm2 + p * kChunk * 16;
    for (Eigen::Index t = 0; t < tags; t += kPanelTags) {
      const float* s = neg2s + t * n;
      __m512 low[kPanelTags];
      for (auto& v : low) v = _mm512_set1_ps(INFINITY);
      for (int j0 = 0; j0 < kChunk; j0 += kPanelMembers) {
        __m512 acc[kPanelMembers][kPanelTags];
        for (auto& row : acc)
          for (auto& v : row) v = _mm512_setzero_ps();
        const float* members = panel + j0 * n * 16;
        for (Eigen::Index r = 0; r < n; ++r) {
          __m512 theta[kPanelMembers];
          for (int i = 0; i < kPanelMembers; ++i)
            theta[i] = _mm512_loadu_ps(members + (i * n + r) * 16);
          for (Eigen::Index q = 0; q < kPanelTags; ++q) {
            const __m512 b = _mm512_set1_ps(s[q * n + r]);
            for (int i = 0; i < kPanelMembers; ++i)
              acc[i][q] = _mm512_fmadd_ps(theta[i], b, acc[i][q]);
          }
        }
        for (int i = 0; i < kPanelMembers; ++i) {
          const __m512 nv = _mm512_loadu_ps(panel_norm2 + (j0 + i) * 16);
          for (Eigen::Index q = 0; q < kPanelTags; ++q)
            low[q] = _mm512_min_ps(low[q], _mm512_add_ps(nv, acc[i][q]));
        }
      }
      for (Eigen::Index q = 0; q < kPanelTags; ++q)
        _mm512_storeu_ps(minima + (t + q) * stride + p * 16, low[q]);
    }
  }
}
#endif

}  // namespace

LandmarcLocator::LandmarcLocator(int k, ReferenceSet refs, Screening screening)
    : k_(std::clamp(k, 1, kMaxK)), refs_(std::move(refs)) {
  if (refs_.signals.rows() != static_cast<Eigen::Index>(refs_.size()) ||
      refs_.positions.rows() != static_cast<Eigen::Index>(refs_.size()))
    throw std::invalid_argument("LandmarcLocator: reference set rows disagree");
  centre_ = refs_.signals.rows() ? Eigen::RowVectorXd(refs_.signals.colwise().mean())
                                 : Eigen::RowVectorXd::Zero(refs_.signals.cols());
  const Eigen::MatrixXd centred = refs_.signals.rowwise() - centre_;
  norm2_ = centred.rowwise().squaredNorm().array();
  norm_ = norm2_.sqrt();
  max_norm_ = norm_.size() ? norm_.maxCoeff() : 0.0;
  screenable_ = refs_.signals.allFinite() && max_norm_ < kScreenedNorm;
  // The float copies in screening order: within each block, member j of
  // chunk c (row begin + kChunk·c + j) sits at begin + j·chunks + c, so the
  // block's products come out as kChunk runs whose element-wise minimum is
  // the minimum of each chunk. Rows past the last reference pad the last
  // chunk with |θ'|² = +inf.
  if (!screenable_) return;  // no float pass: values beyond float's range are not cast
  const Eigen::Index m = refs_.signals.rows();
#if defined(__AVX512F__)
  panels_ = screening == Screening::Best;
#else
  (void)screening;
#endif
  if (panels_) {
    // Panel order: panel p holds chunks 16p..16p+15 as the 16 lanes; for
    // member j and reader r, lane L is row 16·(16p + L) + j, at column
    // (16p + j)·n + r. Rows past the last reference are 0 with |θ'|² = +inf.
    const Eigen::Index n = refs_.signals.cols();
    const Eigen::Index panels = ((m + kChunk - 1) / kChunk + 15) / 16;
    refs_f_.setZero(16, panels * kChunk * n);
    norm2_f_.setConstant(panels * kChunk * 16, INFINITY);
    for (Eigen::Index row = 0; row < m; ++row) {
      const Eigen::Index c = row / kChunk, j = row % kChunk, p = c / 16, lane = c % 16;
      for (Eigen::Index r = 0; r < n; ++r)
        refs_f_(lane, (p * kChunk + j) * n + r) = static_cast<float>(centred(row, r));
      norm2_f_[(p * kChunk + j) * 16 + lane] = static_cast<float>(norm2_[row]);
    }
    return;
  }
  const Eigen::Index padded = (m + kChunk - 1) / kChunk * kChunk;
  refs_f_.setZero(padded, refs_.signals.cols());
  norm2_f_.setConstant(padded, INFINITY);
  for (Eigen::Index begin = 0; begin < padded; begin += kScreenBlock) {
    const Eigen::Index chunks = std::min(kScreenBlock, padded - begin) / kChunk;
    for (Eigen::Index c = 0; c < chunks; ++c)
      for (Eigen::Index j = 0; j < kChunk; ++j) {
        const Eigen::Index row = begin + kChunk * c + j, at = begin + j * chunks + c;
        if (row >= m) continue;
        refs_f_.row(at) = centred.row(row).cast<float>();
        norm2_f_[at] = static_cast<float>(norm2_[row]);
      }
  }
}

Location LandmarcLocator::locate(const Eigen::Ref<const Eigen::VectorXd>& s) const {
  NearestK best(k_);
  BlockArray d2;
  const Eigen::Index m = refs_.signals.rows();
  for (Eigen::Index begin = 0; begin < m; begin += kBlock) {
    const Eigen::Index len = std::min(kBlock, m - begin);
    block_distances(refs_.signals, begin, len, s.data(), d2);
    offer_block(d2, begin, best);
  }
  Location out;
  best.finish(refs_, out);
  return out;
}

namespace {
void check_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Location> out,
                 Eigen::Index readers) {
  if (static_cast<std::size_t>(s.cols()) != out.size())
    throw std::invalid_argument("locate_batch: output size differs from the number of tags");
  if (s.rows() != readers)
    throw std::invalid_argument("locate_batch: signal vectors have the wrong number of readers");
}
}  // namespace

// Screening pays off once a distance costs more than the bookkeeping around
// it: many readers and many references.
bool LandmarcLocator::screened(const Eigen::Ref<const Eigen::MatrixXd>& s) const {
  return screenable_ && refs_.signals.cols() >= 8 && refs_.signals.rows() >= 2 * kBlock &&
         s.cols() >= 4;
}

void LandmarcLocator::locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                   std::span<Location> out) const {
  check_batch(s, out, refs_.signals.cols());
  if (screened(s))
    locate_batch_screened(s, out);
  else
    locate_batch_direct(s, out);
}

void LandmarcLocator::locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                   std::span<Location> out, WorkerPool* workers) const {
  if (!workers || workers->size() <= 1) return locate_batch(s, out);
  WorkerPool& pool = *workers;
  check_batch(s, out, refs_.signals.cols());
  const bool screen = screened(s);  // one choice for the whole batch
  // Groups of whole 64-tag blocks, a few per thread so that a slow core
  // does not hold the others up.
  constexpr Eigen::Index kUnit = 64;
  const Eigen::Index units = (s.cols() + kUnit - 1) / kUnit;
  const Eigen::Index per_task =
      std::max<Eigen::Index>(1, units / (4 * static_cast<Eigen::Index>(pool.size())));
  const Eigen::Index group = per_task * kUnit;
  const auto tasks = static_cast<std::size_t>((s.cols() + group - 1) / group);
  pool.parallel_for(tasks, [&](std::size_t task) {
    const Eigen::Index first = static_cast<Eigen::Index>(task) * group;
    const Eigen::Index count = std::min(group, s.cols() - first);
    const auto part = s.middleCols(first, count);
    const auto part_out =
        out.subspan(static_cast<std::size_t>(first), static_cast<std::size_t>(count));
    if (screen)
      locate_batch_screened(part, part_out);
    else
      locate_batch_direct(part, part_out);
  });
}

void LandmarcLocator::locate_batch_direct(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                          std::span<Location> out) const {
  const Eigen::Index m = refs_.signals.rows();
  // Tags in groups so that the per-tag selection state stays small.
  constexpr Eigen::Index kTagGroup = 64;
  std::vector<NearestK> best;
  best.reserve(kTagGroup);
  BlockArray d2;
  for (Eigen::Index t0 = 0; t0 < s.cols(); t0 += kTagGroup) {
    const Eigen::Index tags = std::min(kTagGroup, s.cols() - t0);
    best.assign(static_cast<std::size_t>(tags), NearestK(k_));
    for (Eigen::Index begin = 0; begin < m; begin += kBlock) {
      const Eigen::Index len = std::min(kBlock, m - begin);
      for (Eigen::Index t = 0; t < tags; ++t) {
        block_distances(refs_.signals, begin, len, s.col(t0 + t).data(), d2);
        offer_block(d2, begin, best[static_cast<std::size_t>(t)]);
      }
    }
    for (Eigen::Index t = 0; t < tags; ++t)
      best[static_cast<std::size_t>(t)].finish(refs_, out[static_cast<std::size_t>(t0 + t)]);
  }
}

namespace {
// The smallest float not below x.
float float_at_least(double x) {
  if (!(x < static_cast<double>(std::numeric_limits<float>::max()))) return INFINITY;
  auto f = static_cast<float>(x);
  if (static_cast<double>(f) < x) f = std::nextafter(f, INFINITY);
  return f;
}

// Keeps the k smallest values offered, ascending.
class SmallestK {
 public:
  explicit SmallestK(int k) : k_(k) {}
  // The k-th smallest so far (+inf until there are k).
  float kth() const { return count_ < k_ ? INFINITY : best_[k_ - 1]; }
  void offer(float v) {
    if (!(v < kth())) return;
    int at = count_ < k_ ? count_++ : k_ - 1;
    for (; at > 0 && best_[at - 1] > v; --at) best_[at] = best_[at - 1];
    best_[at] = v;
  }

 private:
  int k_;
  int count_ = 0;
  float best_[kMaxK];
};
}  // namespace

void LandmarcLocator::locate_batch_screened(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                            std::span<Location> out) const {
  const Eigen::Index m = refs_.signals.rows(), n = refs_.signals.cols();
  constexpr Eigen::Index kTagGroup = 64;
  // With θ' = θ - c and s' = s - c (c = centre_), d² = |θ'|² + |s'|² - 2θ'·s'.
  // The dot product comes from float32 copies of θ' and s': rounding each
  // to float and summing n products in any order errs by at most
  // (2 + n)·u_f·|θ'|·|s'| (u_f = 2^-24; Higham ch. 3). The double parts
  // (centring, norms) err by at most n·u·(|θ'| + |s'|)², u = 2^-53;
  // evaluating |θ'|² - 2θ'·s' in float adds at most 2.02·u_f·(|θ'| + |s'|)².
  // All with a safety factor of 2 to 4, and with the largest |θ'| of the
  // site, so the margin is one number per tag: a reference's
  // partial = |θ'|² - 2θ'·s' (float) gives d² within partial + |s'|² ± margin.
  const double gamma_f = 4.0 * static_cast<double>(n + 8) * 0x1.0p-24;
  const double gamma = 4.0 * static_cast<double>(n + 8) * 0x1.0p-53 + 4.0 * 0x1.0p-24;
  const Eigen::Index chunks = (m + kChunk - 1) / kChunk;
  const Eigen::Index padded = (m + kChunk - 1) / kChunk * kChunk;
  Eigen::MatrixXf dots;
  Eigen::MatrixXf group_f;
  // Each tag's smallest partial per chunk of kChunk references, padded with
  // +inf to kChunk·groups chunks.
  const Eigen::Index groups = (chunks + kChunk - 1) / kChunk;
  Eigen::MatrixXf minima = Eigen::MatrixXf::Constant(groups * kChunk, kTagGroup, INFINITY);
  Eigen::ArrayXf group_min(groups);
  std::vector<Eigen::Index> open_chunks;
  BlockArray d2;
  ChunkArray chunk_d2;
  for (Eigen::Index t0 = 0; t0 < s.cols(); t0 += kTagGroup) {
    const Eigen::Index tags = std::min(kTagGroup, s.cols() - t0);
    const auto group = s.middleCols(t0, tags);
    const Eigen::MatrixXd centred = group.colwise() - centre_.transpose();
    const Eigen::ArrayXd s_norm2 = centred.colwise().squaredNorm().transpose().array();
    const Eigen::ArrayXd s_norm = s_norm2.sqrt();
    // A tag beyond float's range takes the direct path below; its column
    // of the product is zeros rather than a cast out of range.
    group_f.setZero(n, kTagGroup);
    for (Eigen::Index t = 0; t < tags; ++t)
      if (s_norm[t] < kScreenedNorm) group_f.col(t) = centred.col(t).cast<float>();
#if defined(__AVX512F__)
    if (panels_) {
      group_f *= -2.0f;  // exact: a power of two, no overflow below kScreenedNorm
      const Eigen::Index tiles = (tags + kPanelTags - 1) / kPanelTags * kPanelTags;
      panel_minima(refs_f_.data(), norm2_f_.data(), n, groups, group_f.data(), tiles, minima.data(),
                   minima.rows());
    }
#endif
    for (Eigen::Index begin = 0; !panels_ && begin < padded; begin += kScreenBlock) {
      const Eigen::Index len = std::min(kScreenBlock, padded - begin), runs = len / kChunk;
      dots.noalias() = refs_f_.middleRows(begin, len) * group_f.leftCols(tags);  // len x tags
      for (Eigen::Index t = 0; t < tags; ++t) {
        auto chunk_min = minima.col(t).segment(begin / kChunk, runs).array();
        const auto products = dots.col(t).array();
        chunk_min = norm2_f_.segment(begin, runs) - 2.0f * products.head(runs);
        for (Eigen::Index j = 1; j < kChunk; ++j)
          chunk_min = chunk_min.min(norm2_f_.segment(begin + j * runs, runs) -
                                    2.0f * products.segment(j * runs, runs));
      }
    }
    for (Eigen::Index t = 0; t < tags; ++t) {
      const double rb = s_norm[t];
      if (!(rb < kScreenedNorm)) {  // out of float's range: every reference
        out[static_cast<std::size_t>(t0 + t)] = locate(group.col(t));
        continue;
      }
      const double margin =
          2.0 * gamma_f * max_norm_ * rb + gamma * (max_norm_ + rb) * (max_norm_ + rb);
      // Chunk minima come from distinct references, so the k-th smallest
      // (+ |s'|² + margin) bounds from above a d² that at least k references
      // reach; a reference among the k nearest has partial <= that bound
      // - |s'|² + margin, so its chunk's minimum is at most the k-th chunk
      // minimum + 2·margin: the other chunks stay shut.
      // Chunk c belongs to group c mod groups; a group's minimum is the
      // smallest of its chunks' minima, one vector pass for all groups.
      const auto column = minima.col(t).array();
      group_min = column.head(groups);
      for (Eigen::Index j = 1; j < kChunk; ++j)
        group_min = group_min.min(column.segment(j * groups, groups));
      // The k-th smallest chunk minimum is among the chunks of the groups
      // whose minimum is at most the k-th smallest group minimum.
      SmallestK by_group(k_), by_chunk(k_);
      for (Eigen::Index g = 0; g < groups; ++g) by_group.offer(group_min[g]);
      const float group_limit = by_group.kth();
      for (Eigen::Index g = 0; g < groups; ++g) {
        if (!(group_min[g] <= group_limit)) continue;
        for (Eigen::Index j = 0; j < kChunk; ++j) by_chunk.offer(column[g + j * groups]);
      }
      const double limit = static_cast<double>(by_chunk.kth()) + 2.0 * margin;
      const float open = float_at_least(limit);
      open_chunks.clear();
      for (Eigen::Index g = 0; g < groups; ++g) {
        if (!(group_min[g] <= open)) continue;
        for (Eigen::Index j = 0; j < kChunk; ++j) {
          const Eigen::Index c = g + j * groups;
          if (c < chunks && column[c] <= open) open_chunks.push_back(c);  // padding never opens
        }
      }
      // The open chunks in site order, their distances by the direct sum.
      std::sort(open_chunks.begin(), open_chunks.end());
      const double* sv = group.col(t).data();
      NearestK best(k_);
      for (const Eigen::Index c : open_chunks) {
        const Eigen::Index begin = c * kChunk, len = std::min(kChunk, m - begin);
        if (len == kChunk) {
          chunk_distances(refs_.signals, begin, sv, chunk_d2);
          offer_block(chunk_d2, begin, best);
        } else {
          block_distances(refs_.signals, begin, len, sv, d2);
          offer_block(d2, begin, best);
        }
      }
      best.finish(refs_, out[static_cast<std::size_t>(t0 + t)]);
    }
  }
}

}  // namespace landmarc
