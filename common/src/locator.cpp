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
      for (int i = 0; i < count_; ++i) p += (w[i] / total) * refs.positions.row(row_[i]).transpose();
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

void LandmarcLocator::locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                   std::span<Location> out) const {
  if (static_cast<std::size_t>(s.cols()) != out.size())
    throw std::invalid_argument("locate_batch: output size differs from the number of tags");
  if (s.rows() != refs_.signals.cols())
    throw std::invalid_argument("locate_batch: signal vectors have the wrong number of readers");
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

}  // namespace landmarc
