// Exact LANDMARC (CONTRACT 5.4-5.6) behind the algorithm seam: the answers of
// LandmarcLocator, unchanged.
#include "landmarc/algorithms/locator_algorithm.hpp"

#include <algorithm>
#include <span>
#include <unordered_map>

namespace landmarc::algorithms {
namespace {

// `wide` located a reference tag among all references with k + 1
// neighbours; the same tag located from the others alone has the first k of
// them that are not itself (neighbours are ranked by E, then by row, and
// dropping one row keeps the others' order). The position is recomputed
// exactly as LandmarcLocator does: the plain mean of exact matches, else
// the 1/E^2-weighted mean, in neighbour order.
Location without_self(const Location& wide, std::uint32_t self, int k, const ReferenceSet& refs,
                      const std::unordered_map<std::uint32_t, Eigen::Index>& row_of) {
  Location out;
  for (int i = 0; i < wide.count && out.count < k; ++i) {
    if (wide.neighbors[i] == self) continue;
    out.neighbors[out.count] = wide.neighbors[i];
    out.distances[out.count] = wide.distances[i];
    ++out.count;
  }
  int zeros = 0;
  while (zeros < out.count && out.distances[zeros] == 0.0) ++zeros;
  Vec3 p = Vec3::Zero();
  if (zeros > 0) {
    for (int i = 0; i < zeros; ++i)
      p += refs.positions.row(row_of.at(out.neighbors[i])).transpose();
    p /= zeros;
  } else if (out.count > 0) {
    double w[kMaxK];
    double total = 0;
    for (int i = 0; i < out.count; ++i) total += w[i] = 1.0 / (out.distances[i] * out.distances[i]);
    for (int i = 0; i < out.count; ++i)
      p += (w[i] / total) * refs.positions.row(row_of.at(out.neighbors[i])).transpose();
  }
  out.position = p;
  return out;
}

class LandmarcCalibration final : public Calibration {
 public:
  LandmarcCalibration(int k, ReferenceSet refs, WorkerPool* pool)
      : locator_(k, std::move(refs)), pool_(pool) {}
  std::size_t reference_count() const override { return locator_.reference_count(); }
  std::size_t memory_bytes() const override { return sizeof(*this) + locator_.memory_bytes(); }
  void locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s, std::span<Fix> out) const override {
    // A few thousand tags at a time through one buffer, rather than a second
    // array as large as `out` (a Location is 416 bytes): the same answers.
    constexpr std::size_t kBlock = 4096;
    std::vector<Location> locations(std::min(kBlock, out.size()));
    for (std::size_t first = 0; first < out.size(); first += kBlock) {
      const std::size_t n = std::min(kBlock, out.size() - first);
      const auto part =
          s.middleCols(static_cast<Eigen::Index>(first), static_cast<Eigen::Index>(n));
      const std::span<Location> located(locations.data(), n);
      locator_.locate_batch(part, located, pool_);
      for (std::size_t i = 0; i < n; ++i) out[first + i] = {located[i], NAN};
    }
  }

 private:
  LandmarcLocator locator_;
  WorkerPool* pool_;
};

class LandmarcAlgorithm final : public Locator {
 public:
  LandmarcAlgorithm(int k, WorkerPool* pool) : k_(k), pool_(pool) {}
  std::string_view name() const override { return "landmarc"; }
  std::shared_ptr<const Calibration> calibrate(ReferenceSet refs) const override {
    return std::make_shared<LandmarcCalibration>(k_, std::move(refs), pool_);
  }
  // One batch over every reference with k + 1 neighbours instead of one
  // calibration per reference: the same answers, bit for bit.
  std::vector<Fix> leave_one_out(const ReferenceSet& refs) const override {
    const int k = std::clamp(k_, 1, kMaxK);
    if (k == kMaxK || refs.size() < 2) return Locator::leave_one_out(refs);
    std::unordered_map<std::uint32_t, Eigen::Index> row_of;
    for (std::size_t i = 0; i < refs.size(); ++i)
      row_of.emplace(refs.site_index[i], static_cast<Eigen::Index>(i));
    const LandmarcLocator wide(k + 1, refs);
    // The references as queries, a slice at a time: a transposed copy of
    // them all was a tenth of the monitor's peak on the warehouse.
    constexpr Eigen::Index kSlice = 1024;
    const auto m = static_cast<Eigen::Index>(refs.size());
    std::vector<Location> located(refs.size());
    Eigen::MatrixXd s;
    for (Eigen::Index first = 0; first < m; first += kSlice) {
      const Eigen::Index n = std::min(kSlice, m - first);
      s = refs.signals.middleRows(first, n).transpose();
      const std::span<Location> part(located.data() + first, static_cast<std::size_t>(n));
      wide.locate_batch(s, part, pool_);
    }
    std::vector<Fix> out(refs.size());
    for (std::size_t i = 0; i < refs.size(); ++i)
      out[i] = {without_self(located[i], refs.site_index[i], k, refs, row_of), NAN};
    return out;
  }

 private:
  int k_;
  WorkerPool* pool_;
};

}  // namespace

AlgorithmInfo landmarc_algorithm() {
  return {"landmarc", "exact LANDMARC: k nearest reference tags weighted by 1/E^2 (default)", "",
          [](const LocatorConfig& c) { return std::make_unique<LandmarcAlgorithm>(c.k, c.pool); }};
}

}  // namespace landmarc::algorithms
