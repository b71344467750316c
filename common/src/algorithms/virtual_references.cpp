// Virtual reference tags, with every parameter chosen by leave-one-out over
// the reference tags (README: Algorithms).
#include "landmarc/algorithms/virtual_references.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <optional>

#include <spdlog/spdlog.h>

#include "landmarc/evaluation.hpp"
#include "lattice_geometry.hpp"

namespace landmarc::algorithms {
namespace {

using namespace geometry;

constexpr std::size_t kMaxDenseRows = 60'000;  // real + virtual rows kept in memory
constexpr std::size_t kMaxHeldOut = 200;       // reference tags held out per calibration
constexpr int kLocalFit = 16;                  // real references in one local spline
constexpr int kMaxNeighbors = 64;              // largest neighbour count tried
constexpr int kMaxSubdivision = 4;
constexpr double kCoverage = 0.7;          // fraction of fixes meant to fall inside the estimate
constexpr std::size_t kPruneAbove = 2000;  // references: fewer are scanned in full
constexpr double kPruneKeeps = 0.99;       // held-out references whose coarse neighbours it keeps

// Weighted mean of the n nearest of `order` (sorted by d2): 1/E^power
// weights, or the plain mean of exact matches (LANDMARC's rule, CONTRACT 5.6).
template <typename Pos>
Vec3 weighted_mean(const std::vector<std::pair<double, std::uint32_t>>& order, std::size_t n,
                   int power, const Pos& pos) {
  Vec3 p = Vec3::Zero();
  std::size_t zeros = 0;
  while (zeros < n && order[zeros].first == 0.0) ++zeros;
  if (zeros > 0) {
    for (std::size_t i = 0; i < zeros; ++i) p += pos(order[i].second);
    return p / static_cast<double>(zeros);
  }
  double total = 0;
  for (std::size_t i = 0; i < n; ++i) {
    const double w = power == 2   ? 1.0 / order[i].first
                     : power == 1 ? 1.0 / std::sqrt(order[i].first)
                                  : 1.0;
    total += w;
    p += w * pos(order[i].second);
  }
  return p / total;
}

}  // namespace

VirtualReferenceCalibration::VirtualReferenceCalibration(ReferenceSet refs, const Site& site, int k,
                                                         WorkerPool* pool)
    : refs_(std::move(refs)),
      missing_(site.missing_value),
      range_(physical_range(site.signal)),
      pool_(pool) {
  choice_.neighbors = std::clamp(k, 1, kMaxK);
  // Candidates of a tag: the references nearest in signal space (twice k,
  // at least 8) and the virtual ones around their LANDMARC estimate.
  coarse_k_ = std::clamp(2 * k, 8, kMaxK);
  if (refs_.size() >= 3) choose_by_leave_one_out();
  build_lattice(choice_.subdivision);
  coarse_ = std::make_unique<LandmarcLocator>(coarse_k_, refs_);
  if (refs_.size() > kPruneAbove) choose_pruning();
}

namespace {

int strongest(const Eigen::Ref<const Eigen::RowVectorXd>& v) {
  Eigen::Index i = 0;
  v.maxCoeff(&i);
  return static_cast<int>(i);
}

// The `count` readers with the largest values of v, strongest first.
std::vector<int> strongest_readers(const Eigen::Ref<const Eigen::VectorXd>& v, int count) {
  std::vector<int> idx(static_cast<std::size_t>(v.size()));
  for (std::size_t i = 0; i < idx.size(); ++i) idx[i] = static_cast<int>(i);
  const auto n = std::min<std::size_t>(static_cast<std::size_t>(count), idx.size());
  std::partial_sort(idx.begin(), idx.begin() + static_cast<std::ptrdiff_t>(n), idx.end(),
                    [&](int a, int b) { return v[a] > v[b]; });
  idx.resize(n);
  return idx;
}

}  // namespace

void VirtualReferenceCalibration::choose_pruning() {
  const Eigen::Index n = refs_.signals.cols();
  by_strongest_.assign(static_cast<std::size_t>(n), {});
  for (Eigen::Index r = 0; r < refs_.signals.rows(); ++r)
    by_strongest_[static_cast<std::size_t>(strongest(refs_.signals.row(r)))].push_back(
        static_cast<std::uint32_t>(r));
  // Leave-one-out: the fewest strongest readers whose references hold the
  // nearest other reference (the full search's) of at least kPruneKeeps of
  // the held-out reference tags.
  std::vector<int> needed;
  const std::size_t stride = std::max<std::size_t>(1, refs_.size() / kMaxHeldOut);
  std::vector<std::pair<double, std::uint32_t>> d;
  for (std::size_t j = 0; j < refs_.size(); j += stride) {
    const Eigen::VectorXd q = refs_.signals.row(static_cast<Eigen::Index>(j)).transpose();
    d.clear();
    for (Eigen::Index r = 0; r < refs_.signals.rows(); ++r)
      if (static_cast<std::size_t>(r) != j)
        d.emplace_back((refs_.signals.row(r) - q.transpose()).squaredNorm(),
                       static_cast<std::uint32_t>(r));
    const auto keep = std::min<std::size_t>(d.size(), static_cast<std::size_t>(coarse_k_));
    std::partial_sort(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(keep), d.end());
    const auto order = strongest_readers(q, static_cast<int>(n));
    if (keep == 0) continue;
    const int reader = strongest(refs_.signals.row(d[0].second));
    needed.push_back(
        static_cast<int>(std::find(order.begin(), order.end(), reader) - order.begin()) + 1);
  }
  std::sort(needed.begin(), needed.end());
  const auto at =
      static_cast<std::size_t>(std::ceil(kPruneKeeps * static_cast<double>(needed.size())) - 1);
  prune_readers_ = needed.empty() ? 0 : needed[std::min(at, needed.size() - 1)];
  if (prune_readers_ > n / 4) prune_readers_ = 0;  // too little gain
  // The rows bucket after bucket, so that a tag's search streams through
  // memory instead of jumping across the whole matrix.
  rows_.resize(refs_.signals.rows(), n);
  bucket_start_.assign(static_cast<std::size_t>(n) + 1, 0);
  Eigen::Index at_row = 0;
  for (std::size_t b = 0; b < by_strongest_.size(); ++b) {
    bucket_start_[b] = static_cast<std::size_t>(at_row);
    for (std::uint32_t r : by_strongest_[b]) rows_.row(at_row++) = refs_.signals.row(r);
  }
  bucket_start_.back() = static_cast<std::size_t>(at_row);
  spdlog::debug(
      "virtual references: coarse search over the references of each tag's {} "
      "strongest readers",
      prune_readers_);
}

Location VirtualReferenceCalibration::coarse_pruned(
    const Eigen::Ref<const Eigen::VectorXd>& s) const {
  thread_local std::vector<std::pair<double, std::uint32_t>> d;
  d.clear();
  for (int reader : strongest_readers(s, prune_readers_)) {
    const auto& bucket = by_strongest_[static_cast<std::size_t>(reader)];
    const auto first = static_cast<Eigen::Index>(bucket_start_[static_cast<std::size_t>(reader)]);
    for (std::size_t p = 0; p < bucket.size(); ++p)
      d.emplace_back(
          (rows_.row(first + static_cast<Eigen::Index>(p)).transpose() - s).squaredNorm(),
          bucket[p]);
  }
  const auto keep = std::min<std::size_t>(d.size(), static_cast<std::size_t>(coarse_k_));
  std::partial_sort(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(keep), d.end());
  Location loc;
  loc.count = static_cast<int>(keep);
  for (std::size_t i = 0; i < keep; ++i) {
    loc.neighbors[i] = refs_.site_index[d[i].second];
    loc.distances[i] = std::sqrt(d[i].first);
  }
  loc.position = weighted_mean(
      d, keep, 2, [&](std::uint32_t r) { return Vec3(refs_.positions.row(r).transpose()); });
  return loc;
}

void VirtualReferenceCalibration::build_lattice(int subdivision) {
  const auto m = static_cast<Eigen::Index>(refs_.size());
  const Eigen::Index n = refs_.signals.cols();
  owned_.assign(refs_.size(), {});
  Lattice lattice;
  if (subdivision > 1 && is_flat(refs_.positions)) {
    if (auto g = detect_grid(refs_.positions))
      lattice = bilinear_lattice(refs_.positions, refs_.signals, *g, subdivision, false);
    else
      lattice = spline_lattice(refs_.positions, refs_.signals,
                               median_spacing(refs_.positions.leftCols(2)), subdivision, kLocalFit);
  }
  const auto v = static_cast<Eigen::Index>(lattice.pos.size());
  dense_.resize(m + v, n);
  dense_pos_.resize(m + v, 3);
  dense_.topRows(m) = refs_.signals;
  dense_pos_.topRows(m) = refs_.positions;
  for (Eigen::Index i = 0; i < v; ++i) {
    const auto u = static_cast<std::size_t>(i);
    dense_.row(m + i) = lattice.signals[u];
    dense_pos_.row(m + i) = lattice.pos[u];
    owned_[lattice.owner[u]].push_back(static_cast<std::uint32_t>(m + i));
  }
}

void VirtualReferenceCalibration::choose_by_leave_one_out() {
  const auto m = refs_.size();
  const Eigen::Index n = refs_.signals.cols();
  const Points2 p2 = refs_.positions.leftCols(2);
  const bool flat = is_flat(refs_.positions);
  const auto grid = detect_grid(refs_.positions);
  // Lattice steps per axis, as the live lattice uses them.
  double sx = 0, sy = 0;
  if (grid) {
    sx = median_step(grid->xs);
    sy = median_step(grid->ys);
  } else {
    sx = sy = median_spacing(p2);
  }
  const double reach = 1.5 * std::max(sx, sy);
  reach_ = reach;
  const NearestRows references_near(p2, std::max(sx, sy));
  const bool spline_ok = flat && (grid || m <= 2000);
  const std::size_t stride = std::max<std::size_t>(1, m / kMaxHeldOut);
  std::vector<std::uint32_t> held;
  for (std::size_t j = 0; j < m; j += stride) held.push_back(static_cast<std::uint32_t>(j));
  auto held_count = [&](std::size_t) { return held.size(); };

  // Variants: unheard readers counted or left out, times weights 1/E^power
  // for power 2 (LANDMARC), 1 and 0 (plain mean).
  constexpr int kVariants = 6;
  auto skip_of = [](int v) { return v % 2 == 1; };
  auto power_of = [](int v) { return 2 - v / 2; };
  const int max_f = spline_ok ? kMaxSubdivision : 1;
  using PerVariant = std::array<std::vector<double>, kVariants>;
  // err[f][variant][kv - 1]: summed error over the held-out references;
  // per_ref[f][variant][h * kMaxNeighbors + kv - 1]: each one's error;
  // per_x, per_y: where it was located;
  // nearest[f][variant][h]: signal distance to its nearest candidate.
  std::vector<PerVariant> err(static_cast<std::size_t>(max_f) + 1), per_ref(err.size()),
      per_x(err.size()), per_y(err.size()), nearest(err.size());
  for (std::size_t f = 0; f < err.size(); ++f)
    for (int v = 0; v < kVariants; ++v) {
      err[f][v].assign(kMaxNeighbors, 0.0);
      per_ref[f][v].assign(held_count(m) * kMaxNeighbors, NAN);
      per_x[f][v].assign(held_count(m) * kMaxNeighbors, NAN);
      per_y[f][v].assign(held_count(m) * kMaxNeighbors, NAN);
      nearest[f][v].assign(held_count(m), NAN);
    }
  std::vector<int> usable(err.size(), kMaxNeighbors);
  std::vector<std::pair<double, std::uint32_t>> order;
  for (std::size_t h = 0; h < held.size(); ++h) {
    const std::uint32_t j = held[h];
    const Eigen::RowVector2d at = p2.row(j);
    Eigen::VectorXd query = refs_.signals.row(j).transpose();
    for (Eigen::Index i = 0; i < n; ++i)
      if (!range_.contains(query[i])) query[i] = missing_;
    // The coarse step of a tag, on every other reference: nothing here may
    // know where the held-out tag is.
    std::vector<std::pair<double, std::uint32_t>> coarse;
    for (Eigen::Index r = 0; r < static_cast<Eigen::Index>(m); ++r)
      if (r != static_cast<Eigen::Index>(j))
        coarse.emplace_back((refs_.signals.row(r) - query.transpose()).squaredNorm(),
                            static_cast<std::uint32_t>(r));
    const auto keep = std::min<std::size_t>(coarse.size(), static_cast<std::size_t>(coarse_k_));
    std::partial_sort(coarse.begin(), coarse.begin() + static_cast<std::ptrdiff_t>(keep),
                      coarse.end());
    coarse.resize(keep);
    const Vec3 centre3 = weighted_mean(
        coarse, coarse.size(), 2, [&](std::uint32_t r) { return Vec3(p2(r, 0), p2(r, 1), 0.0); });
    const Eigen::RowVector2d centre(centre3.x(), centre3.y());
    // The spline around the coarse estimate, through the references nearest
    // to it (the held-out one excluded).
    const auto local = references_near(centre, kLocalFit, j);
    for (int f = 1; f <= max_f; ++f) {
      if (m * static_cast<std::size_t>(f * f) > kMaxDenseRows) break;
      const auto fi = static_cast<std::size_t>(f);
      // Candidates, as a tag's: the coarse_k_ references nearest in signal
      // space plus, for f > 1, the lattice within reach of their
      // LANDMARC estimate, interpolated from the other references only.
      const auto nc = static_cast<Eigen::Index>(coarse.size());
      Points2 cand_pos(nc, 2);
      Eigen::MatrixXd cand(nc, n);
      for (Eigen::Index i = 0; i < nc; ++i) {
        cand_pos.row(i) = p2.row(coarse[static_cast<std::size_t>(i)].second);
        cand.row(i) = refs_.signals.row(coarse[static_cast<std::size_t>(i)].second);
      }
      if (f > 1) {
        std::vector<Eigen::RowVector2d> pts;
        // The held-out spot sits at the centre of a lattice cell, as a
        // tag's spot in general is off the lattice: on a lattice node an
        // exact spline would find it with one neighbour and no error.
        const double ux = sx / f, uy = sy / f;
        const int a0 = static_cast<int>(std::floor((centre(0) - reach - at(0)) / ux)) - 1;
        const int a1 = static_cast<int>(std::ceil((centre(0) + reach - at(0)) / ux)) + 1;
        const int b0 = static_cast<int>(std::floor((centre(1) - reach - at(1)) / uy)) - 1;
        const int b1 = static_cast<int>(std::ceil((centre(1) + reach - at(1)) / uy)) + 1;
        for (int b = b0; b <= b1; ++b)
          for (int a = a0; a <= a1; ++a) {
            const Eigen::RowVector2d q = at + Eigen::RowVector2d((a + 0.5) * ux, (b + 0.5) * uy);
            if ((q - centre).norm() <= reach) pts.push_back(q);
          }
        Points2 q(static_cast<Eigen::Index>(pts.size()), 2);
        for (std::size_t i = 0; i < pts.size(); ++i) q.row(static_cast<Eigen::Index>(i)) = pts[i];
        const Eigen::MatrixXd v = spline_through(p2, refs_.signals, local, q);
        cand_pos.conservativeResize(nc + q.rows(), 2);
        cand_pos.bottomRows(q.rows()) = q;
        cand.conservativeResize(nc + v.rows(), n);
        cand.bottomRows(v.rows()) = v;
      }
      for (int variant = 0; variant < kVariants; ++variant) {
        const bool skip = skip_of(variant);
        order.clear();
        for (Eigen::Index r = 0; r < cand.rows(); ++r) {
          double d2 = 0;
          for (Eigen::Index i = 0; i < n; ++i) {
            if (skip && query[i] == missing_) continue;
            const double d = cand(r, i) - query[i];
            d2 += d * d;
          }
          order.emplace_back(d2, static_cast<std::uint32_t>(r));
        }
        std::sort(order.begin(), order.end());
        const int top = std::min<int>(kMaxNeighbors, static_cast<int>(order.size()));
        usable[fi] = std::min(usable[fi], top);
        nearest[fi][variant][h] = std::sqrt(order[0].first);
        for (int kv = 1; kv <= top; ++kv) {
          const Vec3 p = weighted_mean(
              order, static_cast<std::size_t>(kv), power_of(variant),
              [&](std::uint32_t r) { return Vec3(cand_pos(r, 0), cand_pos(r, 1), 0.0); });
          const double e = (p.head<2>() - at.transpose()).norm();
          err[fi][variant][static_cast<std::size_t>(kv - 1)] += e;
          const std::size_t slot = h * kMaxNeighbors + static_cast<std::size_t>(kv - 1);
          per_ref[fi][variant][slot] = e;
          per_x[fi][variant][slot] = p.x();
          per_y[fi][variant][slot] = p.y();
        }
      }
    }
  }
  // The least mean error wins; ties keep the simpler choice (smaller f,
  // LANDMARC's weights, every reader counted, fewer neighbours).
  double best = INFINITY;
  int best_variant = 0;
  for (int f = 1; f <= max_f; ++f) {
    if (m * static_cast<std::size_t>(f * f) > kMaxDenseRows) break;
    for (int variant = 0; variant < kVariants; ++variant)
      for (int kv = 1; kv <= usable[static_cast<std::size_t>(f)]; ++kv) {
        const double e =
            err[static_cast<std::size_t>(f)][variant][static_cast<std::size_t>(kv - 1)] /
            static_cast<double>(held.size());
        if (e < best - 1e-12) {
          best = e;
          best_variant = variant;
          choice_ = {f, kv, skip_of(variant), power_of(variant), e, 1.0, 0.0};
        }
      }
  }
  // Per-reference leave-one-out error of the choice, and the scale that makes
  // the neighbours' errors cover kCoverage of the held-out references.
  loo_error_.assign(m, NAN);
  const auto fc = static_cast<std::size_t>(choice_.subdivision);
  for (std::size_t h = 0; h < held.size(); ++h)
    loo_error_[held[h]] =
        per_ref[fc][best_variant]
               [h * kMaxNeighbors + static_cast<std::size_t>(choice_.neighbors - 1)];
  held_ = held;
  // The scale that makes the neighbours' errors, taken around each held-out
  // reference's estimate as a tag's are, cover kCoverage of the held-out
  // references: the conformal quantile (the ceil((n + 1) kCoverage)-th
  // smallest ratio of n), so that a new tag exchangeable with the held-out
  // references falls inside with probability at least kCoverage however few
  // they are (the residual factor below only ever widens it).
  std::vector<double> ratios;
  for (std::size_t h = 0; h < held.size(); ++h) {
    // Around where it was located, as a tag's estimate is published.
    const std::size_t slot = h * kMaxNeighbors + static_cast<std::size_t>(choice_.neighbors - 1);
    const Eigen::RowVector2d located(per_x[fc][best_variant][slot], per_y[fc][best_variant][slot]);
    const double predicted = predicted_error(located, held[h]);
    if (predicted > 0) ratios.push_back(loo_error_[held[h]] / predicted);
  }
  std::sort(ratios.begin(), ratios.end());
  const auto rank =
      static_cast<std::size_t>(std::ceil((static_cast<double>(ratios.size()) + 1) * kCoverage));
  choice_.error_scale = ratios.empty() ? 1.0 : ratios[std::min(rank, ratios.size()) - 1];
  choice_.typical_residual = percentile(nearest[fc][best_variant], 0.5);
  spdlog::debug(
      "virtual references: leave-one-out over {} reference tags chose step 1/{}, {} neighbours, "
      "weights 1/E^{}, unheard readers {}; mean error {:.3f} m, error scale {:.2f}, residual "
      "{:.2f}",
      held.size(), choice_.subdivision, choice_.neighbors, choice_.weight_power,
      choice_.skip_unheard ? "left out" : "counted", choice_.loo_mean_m, choice_.error_scale,
      choice_.typical_residual);
}

double VirtualReferenceCalibration::predicted_error(const Eigen::RowVector2d& at,
                                                    std::optional<std::uint32_t> skip) const {
  // Mean leave-one-out error of the 4 held-out references nearest to `at`.
  std::pair<double, double> best[4];
  int count = 0;
  for (std::uint32_t j : held_) {
    if (j == skip) continue;
    const double d = (refs_.positions.row(j).leftCols<2>() - at).squaredNorm();
    if (count < 4) {
      best[count++] = {d, loo_error_[j]};
      std::sort(best, best + count);
    } else if (d < best[3].first) {
      best[3] = {d, loo_error_[j]};
      std::sort(best, best + 4);
    }
  }
  double sum = 0;
  for (int i = 0; i < count; ++i) sum += best[i].second;
  return count ? sum / count : 0.0;
}

void VirtualReferenceCalibration::locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                               std::span<Fix> out) const {
  if (prune_readers_ > 0) {
    for_each_in_runs(pool_, out.size(), [&](std::size_t c) {
      const auto col = s.col(static_cast<Eigen::Index>(c));
      out[c] = locate_one(col, coarse_pruned(col));
    });
    return;
  }
  std::vector<Location> coarse(out.size());
  coarse_->locate_batch(s, coarse, pool_);
  for_each_in_runs(pool_, out.size(), [&](std::size_t c) {
    out[c] = locate_one(s.col(static_cast<Eigen::Index>(c)), coarse[c]);
  });
}

Fix VirtualReferenceCalibration::locate_one(const Eigen::Ref<const Eigen::VectorXd>& s,
                                            const Location& coarse) const {
  Fix fix;
  fix.location = coarse;
  if (coarse.count == 0) return fix;
  const Eigen::Index n = s.size();
  Eigen::VectorXd q = s;
  bool any_heard = false;
  for (Eigen::Index i = 0; i < n; ++i) {
    if (!range_.contains(q[i])) q[i] = missing_;
    any_heard |= q[i] != missing_;
  }
  const bool skip = choice_.skip_unheard && any_heard;
  thread_local std::vector<std::pair<double, std::uint32_t>> order;
  order.clear();
  auto offer = [&](std::uint32_t row) {
    double d2 = 0;
    for (Eigen::Index i = 0; i < n; ++i) {
      if (skip && q[i] == missing_) continue;
      const double d = dense_(row, i) - q[i];
      d2 += d * d;
    }
    order.emplace_back(d2, row);
  };
  for (int i = 0; i < coarse.count; ++i) {
    const std::uint32_t row = row_of(coarse.neighbors[static_cast<std::size_t>(i)]);
    offer(row);
    for (std::uint32_t v : owned_[row])
      if ((dense_pos_.row(v).leftCols<2>() - coarse.position.head<2>().transpose()).squaredNorm() <=
          reach_ * reach_)
        offer(v);
  }
  const std::size_t kv = std::min(order.size(), static_cast<std::size_t>(choice_.neighbors));
  std::partial_sort(order.begin(), order.begin() + static_cast<std::ptrdiff_t>(kv), order.end());
  const double residual = order.empty() ? 0.0 : std::sqrt(order.front().first);
  fix.location.position = weighted_mean(order, kv, choice_.weight_power, [&](std::uint32_t r) {
    return Vec3(dense_pos_.row(r).transpose());
  });
  fix.location.count = std::min(coarse.count, kMaxK);
  fix.signal_residual = signal_residual(q, coarse);
  if (!held_.empty())
    // A tag whose vector is farther from the map than the held-out
    // references were is noisier than they were: the estimate grows with it.
    fix.error_m =
        choice_.error_scale *
        predicted_error(fix.location.position.head<2>().transpose(), std::nullopt) *
        std::max(1.0, choice_.typical_residual > 0 ? residual / choice_.typical_residual : 1.0);
  return fix;
}

double VirtualReferenceCalibration::signal_residual(const Eigen::Ref<const Eigen::VectorXd>& q,
                                                    const Location& coarse) const {
  // Against the real neighbours (a virtual row blends heard and unheard
  // values where a reader fades out), with LANDMARC's 1/E^2 weights, over
  // the readers that heard the tag and every neighbour.
  std::array<std::uint32_t, kMaxK> rows{};
  std::array<double, kMaxK> w{};
  double total = 0;
  for (int j = 0; j < coarse.count; ++j) {
    const auto u = static_cast<std::size_t>(j);
    rows[u] = row_of(coarse.neighbors[u]);
    const double e = coarse.distances[u];
    w[u] = e > 0 ? 1.0 / (e * e) : 1e12;
    total += w[u];
  }
  double sum = 0;
  int readers = 0;
  for (Eigen::Index i = 0; i < q.size(); ++i) {
    if (q[i] == missing_) continue;
    double map = 0;
    bool heard = true;
    for (int j = 0; j < coarse.count && heard; ++j) {
      const double v = refs_.signals(rows[static_cast<std::size_t>(j)], i);
      heard = v != missing_;
      map += w[static_cast<std::size_t>(j)] * v;
    }
    if (!heard) continue;
    sum += q[i] - map / total;
    ++readers;
  }
  return readers > 0 ? sum / readers : NAN;
}

std::size_t VirtualReferenceCalibration::memory_bytes() const {
  const auto doubles = [](const auto& m) {
    return sizeof(double) * static_cast<std::size_t>(m.size());
  };
  const auto rows = [](const std::vector<std::vector<std::uint32_t>>& v) {
    std::size_t n = sizeof(std::vector<std::uint32_t>) * v.capacity();
    for (const auto& r : v) n += sizeof(std::uint32_t) * r.capacity();
    return n;
  };
  return sizeof(*this) + refs_.memory_bytes() + doubles(dense_) + doubles(dense_pos_) +
         rows(owned_) + rows(by_strongest_) + doubles(rows_) +
         sizeof(double) * loo_error_.capacity() + sizeof(std::uint32_t) * held_.capacity() +
         sizeof(std::size_t) * bucket_start_.capacity() + (coarse_ ? coarse_->memory_bytes() : 0);
}

std::uint32_t VirtualReferenceCalibration::row_of(std::uint32_t site_index) const {
  auto it = std::lower_bound(refs_.site_index.begin(), refs_.site_index.end(), site_index);
  return static_cast<std::uint32_t>(it - refs_.site_index.begin());
}

AlgorithmInfo vire_algorithm() {
  return {"vire",
          "virtual reference tags (bilinear on a grid, thin-plate spline otherwise); step, "
          "neighbours and unheard readers chosen by leave-one-out",
          "", [](const LocatorConfig& c) {
            return std::make_unique<CalibrationLocator<VirtualReferenceCalibration>>(
                "vire", *c.site, c.k, c.pool);
          }};
}

}  // namespace landmarc::algorithms
