#include "landmarc/locator.hpp"

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace landmarc {
namespace {

// Reference rows handled per block: the block's signal rows (block x readers
// doubles) stay in L1/L2 while every tag of a batch is compared with them.
constexpr Eigen::Index kBlock = 256;

using BlockArray = Eigen::Array<double, Eigen::Dynamic, 1, 0, kBlock, 1>;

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

inline void offer_block(const BlockArray& d2, Eigen::Index begin, NearestK& best) {
  for (Eigen::Index b = 0; b < d2.size(); ++b)
    if (d2[b] < best.bound()) best.offer(d2[b], static_cast<std::uint32_t>(begin + b));
}

}  // namespace

LandmarcLocator::LandmarcLocator(int k, ReferenceSet refs)
    : k_(std::clamp(k, 1, kMaxK)), refs_(std::move(refs)) {
  if (refs_.signals.rows() != static_cast<Eigen::Index>(refs_.size()) ||
      refs_.positions.rows() != static_cast<Eigen::Index>(refs_.size()))
    throw std::invalid_argument("LandmarcLocator: reference set rows disagree");
  centre_ = refs_.signals.rows() ? Eigen::RowVectorXd(refs_.signals.colwise().mean())
                                 : Eigen::RowVectorXd::Zero(refs_.signals.cols());
  const Eigen::MatrixXd centred = refs_.signals.rowwise() - centre_;
  refs_f_ = centred.cast<float>();
  norm2_ = centred.rowwise().squaredNorm().array();
  norm_ = norm2_.sqrt();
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
  return refs_.signals.cols() >= 8 && refs_.signals.rows() >= 2 * kBlock && s.cols() >= 4;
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
                                   std::span<Location> out, WorkerPool& pool) const {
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

// The k smallest upper bounds seen so far (a max-heap of size k): its top is
// the threshold T such that at least k references have a true d2 <= T.
class UpperBoundK {
 public:
  explicit UpperBoundK(int k) : k_(k) {}
  double threshold() const {
    return static_cast<int>(heap_.size()) < k_ ? INFINITY : heap_.front();
  }
  void offer(double upper) {
    if (static_cast<int>(heap_.size()) < k_) {
      heap_.push_back(upper);
      std::push_heap(heap_.begin(), heap_.end());
    } else if (upper < heap_.front()) {
      std::pop_heap(heap_.begin(), heap_.end());
      heap_.back() = upper;
      std::push_heap(heap_.begin(), heap_.end());
    }
  }

 private:
  int k_;
  std::vector<double> heap_;
};

struct Candidate {
  double lower;
  std::uint32_t row;
};

}  // namespace

void LandmarcLocator::locate_batch_screened(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                            std::span<Location> out) const {
  const Eigen::Index m = refs_.signals.rows(), n = refs_.signals.cols();
  constexpr Eigen::Index kTagGroup = 64, kRefBlock = 1024;
  // With θ' = θ - c and s' = s - c (c = centre_), d² = |θ'|² + |s'|² - 2θ'·s'.
  // The dot product comes from float32 copies of θ' and s': rounding each
  // to float and summing n products in any order errs by at most
  // (2 + n)·u_f·|θ'|·|s'| (u_f = 2^-24; Higham ch. 3). The double parts
  // (centring, norms, the direct sum the survivors get below) err by at
  // most n·u·(|θ'| + |s'|)², u = 2^-53. Both with a safety factor of 4.
  const double gamma_f = 4.0 * static_cast<double>(n + 8) * 0x1.0p-24;
  const double gamma = 4.0 * static_cast<double>(n + 8) * 0x1.0p-53;
  Eigen::MatrixXf dots;
  Eigen::MatrixXf group_f;
  Eigen::ArrayXd lower(kRefBlock), margin(kRefBlock);
  std::vector<UpperBoundK> bounds;
  std::vector<std::vector<Candidate>> candidates(static_cast<std::size_t>(kTagGroup));
  for (Eigen::Index t0 = 0; t0 < s.cols(); t0 += kTagGroup) {
    const Eigen::Index tags = std::min(kTagGroup, s.cols() - t0);
    const auto group = s.middleCols(t0, tags);
    const Eigen::MatrixXd centred = group.colwise() - centre_.transpose();
    group_f = centred.cast<float>();
    const Eigen::ArrayXd s_norm2 = centred.colwise().squaredNorm().transpose().array();
    const Eigen::ArrayXd s_norm = s_norm2.sqrt();
    bounds.assign(static_cast<std::size_t>(tags), UpperBoundK(k_));
    for (auto& c : candidates) c.clear();
    for (Eigen::Index begin = 0; begin < m; begin += kRefBlock) {
      const Eigen::Index len = std::min(kRefBlock, m - begin);
      dots.noalias() = refs_f_.middleRows(begin, len) * group_f;  // len x tags
      const auto a = norm2_.segment(begin, len);
      const auto ra = norm_.segment(begin, len);
      for (Eigen::Index t = 0; t < tags; ++t) {
        auto& bound = bounds[static_cast<std::size_t>(t)];
        auto& cand = candidates[static_cast<std::size_t>(t)];
        const double b = s_norm2[t], rb = s_norm[t];
        // Vectorised bounds for the whole block, then a cheap scalar scan.
        margin.head(len) = 2.0 * gamma_f * ra * rb + gamma * (ra + rb).square();
        lower.head(len) = (a + b - 2.0 * dots.col(t).array().cast<double>()) - margin.head(len);
        double threshold = bound.threshold();
        for (Eigen::Index r = 0; r < len; ++r) {
          if (lower[r] > threshold) continue;  // k others are surely nearer
          cand.push_back({lower[r], static_cast<std::uint32_t>(begin + r)});
          bound.offer(lower[r] + 2.0 * margin[r]);
          threshold = bound.threshold();
        }
      }
    }
    // Exact distances of the survivors, in site order so ties resolve as in locate().
    for (Eigen::Index t = 0; t < tags; ++t) {
      const double threshold = bounds[static_cast<std::size_t>(t)].threshold();
      const double* sv = group.col(t).data();
      NearestK best(k_);
      for (const auto& c : candidates[static_cast<std::size_t>(t)]) {
        if (c.lower > threshold) continue;
        double d2 = 0;
        for (Eigen::Index i = 0; i < n; ++i) {
          const double d = refs_.signals(c.row, i) - sv[i];
          d2 += d * d;
        }
        if (d2 < best.bound()) best.offer(d2, c.row);
      }
      best.finish(refs_, out[static_cast<std::size_t>(t0 + t)]);
    }
  }
}

}  // namespace landmarc
