// The lattice posterior, with its noise level and error scale chosen by
// leave-one-out over the reference tags (README: Algorithms).
#include "landmarc/algorithms/lattice_posterior.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numeric>

#include <spdlog/spdlog.h>

#include "landmarc/algorithms/tracking_filter.hpp"
#include "landmarc/algorithms/transmit_offset.hpp"
#include "landmarc/evaluation.hpp"
#include "lattice_geometry.hpp"

namespace landmarc::algorithms {
namespace {

using namespace geometry;

constexpr std::size_t kMaxLatticeRows = 60'000;  // lattice points kept in memory
constexpr int kMaxSubdivision = 4;
constexpr std::size_t kMaxHeldOut = 200;  // reference tags held out per calibration
constexpr int kLocalFit = 16;             // real references in one local spline
constexpr double kCoverage = 0.7;         // fraction of fixes meant to fall inside the estimate
// σ tried, as multiples of the held-out references' residual RMS.
constexpr std::array<double, 9> kSigmaFactors = {0.25, 0.35, 0.5, 0.7, 1.0, 1.4, 2.0, 2.8, 4.0};

// Squared signal distance of every candidate (rows of `values`) to q over
// `readers`.
template <typename Values>
void distances(const Values& values, const Eigen::Ref<const Eigen::VectorXd>& q,
               const std::vector<int>& readers, std::vector<double>& d2) {
  d2.resize(static_cast<std::size_t>(values.rows()));
  for (Eigen::Index c = 0; c < values.rows(); ++c) {
    double sum = 0;
    for (int i : readers) {
      const double d = values(c, i) - q[i];
      sum += d * d;
    }
    d2[static_cast<std::size_t>(c)] = sum;
  }
}

struct Posterior {
  Vec3 mean = Vec3::Zero();
  double radius70 = 0;      // radius around the mean holding 70 % of the weight
  std::size_t nearest = 0;  // the candidate nearest the mean (the first of equals)
};

// One candidate's weight and squared distance from the posterior mean.
struct Weighed {
  double r2;
  double w;
  std::size_t c;
  bool operator<(const Weighed& o) const { return r2 != o.r2 ? r2 < o.r2 : c < o.c; }
};

// Posterior mean of the candidates at `pos(c)` with squared distances d2
// under a Gaussian likelihood of σ per reader.
template <typename Pos>
Posterior summarize(const std::vector<double>& d2, double sigma, const Pos& pos,
                    std::vector<Weighed>& scratch) {
  Posterior p;
  if (d2.empty()) return p;
  const double lowest = *std::min_element(d2.begin(), d2.end());
  const double scale = -0.5 / (sigma * sigma);
  double total = 0;
  scratch.resize(d2.size());
  for (std::size_t c = 0; c < d2.size(); ++c) {
    const double w = std::exp((d2[c] - lowest) * scale);
    total += w;
    p.mean += w * pos(c);
    scratch[c].w = w;
    scratch[c].c = c;
  }
  p.mean /= total;
  for (auto& e : scratch) e.r2 = (pos(e.c) - p.mean).template head<2>().squaredNorm();
  std::sort(scratch.begin(), scratch.end());
  p.nearest = scratch.front().c;
  double held = 0;
  for (const auto& e : scratch) {
    held += e.w;
    p.radius70 = std::sqrt(e.r2);
    if (held >= kCoverage * total) break;
  }
  return p;
}

// The readers a vector was heard by (all of them when none was: then the
// vector is compared as LANDMARC compares it).
std::vector<int> heard_readers(const Eigen::Ref<const Eigen::VectorXd>& q, double missing) {
  std::vector<int> readers;
  for (Eigen::Index i = 0; i < q.size(); ++i)
    if (q[i] != missing) readers.push_back(static_cast<int>(i));
  if (readers.empty())
    for (Eigen::Index i = 0; i < q.size(); ++i) readers.push_back(static_cast<int>(i));
  return readers;
}

// How far a vector is from the map: the RMS per reader of its distance to
// the best-fitting candidate.
double misfit(const std::vector<double>& d2, std::size_t readers) {
  if (d2.empty() || readers == 0) return 0;
  return std::sqrt(*std::min_element(d2.begin(), d2.end()) / static_cast<double>(readers));
}

// A conservative σ where no reference tag can be held out: a few dB of RSSI,
// half a power level.
double default_sigma(const Site& site) { return site.signal == SignalKind::PowerLevel ? 0.5 : 3.0; }

}  // namespace

LatticePosteriorCalibration::LatticePosteriorCalibration(ReferenceSet refs, const Site& site, int k,
                                                         WorkerPool* pool)
    : refs_(std::move(refs)),
      missing_(site.missing_value),
      range_(physical_range(site.signal)),
      pool_(pool) {
  choice_.sigma = default_sigma(site);
  coarse_k_ = std::clamp(2 * k, 8, kMaxK);
  if (refs_.size() == 0) return;
  spacing_ = refs_.size() >= 2 ? median_spacing(refs_.positions.leftCols(2)) : 1.0;
  if (!(spacing_ > 0)) spacing_ = 1.0;
  build_lattice();
  build_index();
  coarse_ = std::make_unique<LandmarcLocator>(coarse_k_, refs_);
  if (refs_.size() >= 3) choose_by_leave_one_out();
}

void LatticePosteriorCalibration::build_lattice() {
  const auto m = refs_.size();
  int f = kMaxSubdivision;
  while (f > 1 && m * static_cast<std::size_t>(f * f) > kMaxLatticeRows) --f;
  Lattice lattice;
  const auto grid = is_flat(refs_.positions) ? detect_grid(refs_.positions) : std::nullopt;
  if (grid) {
    lattice = bilinear_lattice(refs_.positions, refs_.signals, *grid, f, true);
    step_ = std::min(median_step(grid->xs), median_step(grid->ys)) / f;
  } else {
    // The real references, and where they lie in a plane (and are few enough
    // for splines) the spline lattice near them.
    for (std::size_t r = 0; r < m; ++r) {
      lattice.pos.push_back(refs_.positions.row(static_cast<Eigen::Index>(r)));
      lattice.signals.push_back(refs_.signals.row(static_cast<Eigen::Index>(r)));
    }
    step_ = spacing_;
    if (is_flat(refs_.positions) && f > 1 && m <= 2000) {
      step_ = spacing_ / f;
      Lattice around = spline_lattice(refs_.positions, refs_.signals, spacing_, f, kLocalFit);
      lattice.pos.insert(lattice.pos.end(), around.pos.begin(), around.pos.end());
      lattice.signals.insert(lattice.signals.end(), around.signals.begin(), around.signals.end());
    } else {
      f = 1;
    }
  }
  choice_.subdivision = f;
  const auto rows = static_cast<Eigen::Index>(lattice.pos.size());
  map_.resize(rows, refs_.signals.cols());
  pos_.resize(rows, 3);
  for (Eigen::Index i = 0; i < rows; ++i) {
    map_.row(i) = lattice.signals[static_cast<std::size_t>(i)];
    pos_.row(i) = lattice.pos[static_cast<std::size_t>(i)];
  }
}

void LatticePosteriorCalibration::build_index() {
  const Eigen::RowVector2d lo = pos_.leftCols<2>().colwise().minCoeff();
  const Eigen::RowVector2d hi = pos_.leftCols<2>().colwise().maxCoeff();
  origin_ = lo;
  cells_x_ = static_cast<std::size_t>(std::floor((hi(0) - lo(0)) / spacing_)) + 1;
  cells_y_ = static_cast<std::size_t>(std::floor((hi(1) - lo(1)) / spacing_)) + 1;
  std::vector<std::uint32_t> cell_of(static_cast<std::size_t>(pos_.rows()));
  cell_start_.assign(cells_x_ * cells_y_ + 1, 0);
  for (Eigen::Index r = 0; r < pos_.rows(); ++r) {
    const auto cx =
        std::min(cells_x_ - 1, static_cast<std::size_t>((pos_(r, 0) - lo(0)) / spacing_));
    const auto cy =
        std::min(cells_y_ - 1, static_cast<std::size_t>((pos_(r, 1) - lo(1)) / spacing_));
    cell_of[static_cast<std::size_t>(r)] = static_cast<std::uint32_t>(cy * cells_x_ + cx);
    ++cell_start_[cy * cells_x_ + cx + 1];
  }
  std::partial_sum(cell_start_.begin(), cell_start_.end(), cell_start_.begin());
  cell_rows_.resize(cell_of.size());
  std::vector<std::uint32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (std::size_t r = 0; r < cell_of.size(); ++r)
    cell_rows_[fill[cell_of[r]]++] = static_cast<std::uint32_t>(r);
}

void LatticePosteriorCalibration::window(const Eigen::RowVector2d& at, double radius,
                                         std::vector<std::uint32_t>& out) const {
  out.clear();
  auto cell = [&](double v, double o, std::size_t cells) {
    const double c = std::floor((v - o) / spacing_);
    return static_cast<std::size_t>(std::clamp(c, 0.0, static_cast<double>(cells - 1)));
  };
  const auto x0 = cell(at(0) - radius, origin_(0), cells_x_);
  const auto x1 = cell(at(0) + radius, origin_(0), cells_x_);
  const auto y0 = cell(at(1) - radius, origin_(1), cells_y_);
  const auto y1 = cell(at(1) + radius, origin_(1), cells_y_);
  const double r2 = radius * radius;
  for (std::size_t cy = y0; cy <= y1; ++cy)
    for (std::size_t cx = x0; cx <= x1; ++cx) {
      const auto c = cy * cells_x_ + cx;
      for (auto i = cell_start_[c]; i < cell_start_[c + 1]; ++i) {
        const auto r = cell_rows_[i];
        if ((pos_.row(r).leftCols<2>() - at).squaredNorm() <= r2) out.push_back(r);
      }
    }
}

void LatticePosteriorCalibration::choose_by_leave_one_out() {
  const auto m = refs_.size();
  const Eigen::Index n = refs_.signals.cols();
  const Points2 p2 = refs_.positions.leftCols(2);
  const NearestRows nearest(p2, spacing_);
  const double radius = kWindowSpacings * spacing_;
  const std::size_t stride = std::max<std::size_t>(1, m / kMaxHeldOut);
  // Per held-out reference: its candidates' squared distances and positions,
  // kept until the residual RMS fixes the σ to try.
  struct Held {
    std::uint32_t row;
    std::size_t readers;
    std::vector<double> d2;
    Eigen::Matrix<double, Eigen::Dynamic, 3> pos;
  };
  std::vector<Held> held;
  double residual_sum = 0;
  std::size_t residual_count = 0;
  std::vector<std::uint32_t> near_rows;
  for (std::size_t j = 0; j < m; j += stride) {
    const auto jr = static_cast<std::uint32_t>(j);
    Eigen::VectorXd q = refs_.signals.row(static_cast<Eigen::Index>(j)).transpose();
    for (Eigen::Index i = 0; i < n; ++i)
      if (!range_.contains(q[i])) q[i] = missing_;
    const auto readers = heard_readers(q, missing_);
    // The map at the held-out spot from the others only: its misfit is what
    // a tag's vector differs from the map by (the spot's own noise and the
    // interpolation's), so σ is sought around it.
    const auto around = nearest(p2.row(j), kLocalFit, jr);
    if (around.size() < 3) continue;
    const Eigen::MatrixXd at_spot = spline_through(p2, refs_.signals, around, p2.row(j));
    for (int i : readers) {
      if (q[i] == missing_) continue;
      const double d = q[i] - at_spot(0, i);
      residual_sum += d * d;
      ++residual_count;
    }
    // The coarse step of a tag on every other reference, then the lattice
    // around its estimate filled by a spline through the references nearest
    // to that estimate (the held-out one excluded: the map has no hole).
    std::vector<std::pair<double, std::uint32_t>> coarse;
    for (Eigen::Index r = 0; r < static_cast<Eigen::Index>(m); ++r)
      if (r != static_cast<Eigen::Index>(j))
        coarse.emplace_back((refs_.signals.row(r) - q.transpose()).squaredNorm(),
                            static_cast<std::uint32_t>(r));
    const auto keep = std::min<std::size_t>(coarse.size(), static_cast<std::size_t>(coarse_k_));
    std::partial_sort(coarse.begin(), coarse.begin() + static_cast<std::ptrdiff_t>(keep),
                      coarse.end());
    Eigen::RowVector2d centre = Eigen::RowVector2d::Zero();
    double total = 0;
    for (std::size_t i = 0; i < keep; ++i) {
      const double w = coarse[i].first > 0 ? 1.0 / coarse[i].first : 1e12;
      centre += w * p2.row(coarse[i].second);
      total += w;
    }
    centre /= total;
    window(centre, radius, near_rows);
    if (near_rows.empty()) continue;
    const auto local = nearest(centre, kLocalFit, jr);
    Held h{jr, readers.size(), {}, Eigen::Matrix<double, Eigen::Dynamic, 3>(near_rows.size(), 3)};
    Points2 q2(static_cast<Eigen::Index>(near_rows.size()), 2);
    for (std::size_t i = 0; i < near_rows.size(); ++i) {
      h.pos.row(static_cast<Eigen::Index>(i)) = pos_.row(near_rows[i]);
      q2.row(static_cast<Eigen::Index>(i)) = pos_.row(near_rows[i]).leftCols<2>();
    }
    distances(spline_through(p2, refs_.signals, local, q2), q, readers, h.d2);
    held.push_back(std::move(h));
  }
  if (held.empty() || residual_count == 0) return;
  choice_.residual_rms = std::sqrt(residual_sum / static_cast<double>(residual_count));
  const double base = std::max(choice_.residual_rms, 1e-3);
  std::vector<Weighed> scratch;
  double best = INFINITY;
  for (double factor : kSigmaFactors) {
    const double sigma = base * factor;
    double sum = 0;
    for (const auto& h : held) {
      const auto p = summarize(
          h.d2, sigma,
          [&](std::size_t c) { return Vec3(h.pos.row(static_cast<Eigen::Index>(c)).transpose()); },
          scratch);
      sum += (p.mean.head<2>() - refs_.positions.row(h.row).leftCols<2>().transpose()).norm();
    }
    const double mean = sum / static_cast<double>(held.size());
    if (mean < best - 1e-12) {
      best = mean;
      choice_.sigma = sigma;
    }
  }
  choice_.loo_mean_m = best;
  // The error estimate's scale: the conformal 70 % rank of the held-out
  // references' errors over their posterior's 70 % radius, that radius
  // grown where a vector fits the map worse than a held-out one typically
  // did (a tag measured apart from the references is noisier than they are).
  std::vector<double> misfits;
  for (const auto& h : held) misfits.push_back(misfit(h.d2, h.readers));
  choice_.typical_misfit = percentile(misfits, 0.5);
  std::vector<double> ratios;
  for (const auto& h : held) {
    const auto p = summarize(
        h.d2, choice_.sigma,
        [&](std::size_t c) { return Vec3(h.pos.row(static_cast<Eigen::Index>(c)).transpose()); },
        scratch);
    const double e =
        (p.mean.head<2>() - refs_.positions.row(h.row).leftCols<2>().transpose()).norm();
    ratios.push_back(e / (std::max(p.radius70, 0.5 * step_) * misfit_factor(h.d2, h.readers)));
  }
  std::sort(ratios.begin(), ratios.end());
  const auto rank =
      static_cast<std::size_t>(std::ceil(kCoverage * static_cast<double>(ratios.size() + 1)));
  choice_.error_scale = ratios[std::min(rank, ratios.size()) - 1];
  spdlog::debug(
      "lattice posterior: {} lattice points (step {:.3f} m), sigma {:.3g} (residual rms {:.3g}), "
      "leave-one-out mean {:.3f} m over {} references, error scale {:.3g}",
      map_.rows(), step_, choice_.sigma, choice_.residual_rms, best, held.size(),
      choice_.error_scale);
}

double LatticePosteriorCalibration::misfit_factor(const std::vector<double>& d2,
                                                  std::size_t readers) const {
  if (!(choice_.typical_misfit > 0)) return 1;
  return std::max(1.0, misfit(d2, readers) / choice_.typical_misfit);
}

void LatticePosteriorCalibration::locate_batch(const Eigen::Ref<const Eigen::MatrixXd>& s,
                                               std::span<Fix> out) const {
  if (!coarse_) {
    std::fill(out.begin(), out.end(), Fix{});
    return;
  }
  // Values outside the physical range are unheard for the coarse step too,
  // so a glitch cannot move the window the posterior looks at.
  const auto in_range = [&](double v) { return range_.contains(v); };
  const bool clean = s.unaryExpr(in_range).all();
  Eigen::MatrixXd cleaned;
  if (!clean) cleaned = s.unaryExpr([&](double v) { return range_.contains(v) ? v : missing_; });
  const Eigen::Ref<const Eigen::MatrixXd> q =
      clean ? s : Eigen::Ref<const Eigen::MatrixXd>(cleaned);
  std::vector<Location> coarse(out.size());
  coarse_->locate_batch(q, coarse, pool_);
  for_each_in_runs(pool_, out.size(), [&](std::size_t c) {
    out[c] = locate_one(q.col(static_cast<Eigen::Index>(c)), coarse[c]);
  });
}

Fix LatticePosteriorCalibration::locate_one(const Eigen::Ref<const Eigen::VectorXd>& s,
                                            const Location& coarse) const {
  Fix fix;
  fix.location = coarse;
  if (coarse.count == 0) return fix;
  Eigen::VectorXd q = s;
  for (Eigen::Index i = 0; i < q.size(); ++i)
    if (!range_.contains(q[i])) q[i] = missing_;
  const auto readers = heard_readers(q, missing_);
  thread_local std::vector<std::uint32_t> rows;
  thread_local std::vector<double> d2;
  thread_local std::vector<Weighed> scratch;
  window(coarse.position.head<2>().transpose(), kWindowSpacings * spacing_, rows);
  if (rows.empty()) return fix;
  d2.resize(rows.size());
  for (std::size_t c = 0; c < rows.size(); ++c) {
    double sum = 0;
    for (int i : readers) {
      const double d = map_(rows[c], i) - q[i];
      sum += d * d;
    }
    d2[c] = sum;
  }
  const auto p = summarize(
      d2, choice_.sigma, [&](std::size_t c) { return Vec3(pos_.row(rows[c]).transpose()); },
      scratch);
  fix.location.position = p.mean;
  fix.error_m =
      choice_.error_scale * std::max(p.radius70, 0.5 * step_) * misfit_factor(d2, readers.size());
  // The tag's values minus the map at the lattice point nearest the mean,
  // over the readers that heard it and whose map there is heard too.
  const std::size_t nearest = p.nearest;
  double sum = 0;
  int used = 0;
  for (int i : readers) {
    const double map = map_(rows[nearest], i);
    if (q[i] == missing_ || map <= missing_) continue;
    sum += q[i] - map;
    ++used;
  }
  fix.signal_residual = used > 0 ? sum / used : NAN;
  return fix;
}

std::size_t LatticePosteriorCalibration::memory_bytes() const {
  return sizeof(*this) + refs_.memory_bytes() +
         sizeof(double) * static_cast<std::size_t>(map_.size() + pos_.size()) +
         sizeof(std::uint32_t) * (cell_start_.capacity() + cell_rows_.capacity()) +
         (coarse_ ? coarse_->memory_bytes() : 0);
}

AlgorithmInfo posterior_algorithm() {
  return {"posterior",
          "posterior mean over a fine lattice of the readers' signal maps, Gaussian per reader; "
          "noise level and error scale chosen by leave-one-out",
          "", [](const LocatorConfig& c) {
            return std::make_unique<CalibrationLocator<LatticePosteriorCalibration>>(
                "posterior", *c.site, c.k, c.pool);
          }};
}

AlgorithmInfo posterior_kalman_algorithm() {
  return {"posterior-kalman", "posterior, then the tracking filter of vire-kalman", "",
          [](const LocatorConfig& c) {
            return std::make_unique<TrackedLocator>("posterior-kalman",
                                                    posterior_algorithm().make(c));
          }};
}

AlgorithmInfo posterior_offset_kalman_algorithm() {
  return {"posterior-offset-kalman",
          "each tag's transmit offset learned and subtracted as in vire-offset, then posterior, "
          "then the tracking filter",
          "", [](const LocatorConfig& c) {
            return std::make_unique<TrackedLocator>(
                "posterior-offset-kalman",
                std::make_unique<TransmitOffsetLocator>("posterior-offset",
                                                        posterior_algorithm().make(c), *c.site));
          }};
}

}  // namespace landmarc::algorithms
