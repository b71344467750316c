// Geometry of reference-tag layouts (lattice_geometry.hpp).
#include "lattice_geometry.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <numeric>

#include "landmarc/evaluation.hpp"

namespace landmarc::algorithms::geometry {
namespace {

std::vector<double> distinct(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  std::vector<double> out;
  for (double x : v)
    if (out.empty() || x - out.back() > 1e-6) out.push_back(x);
  return out;
}

}  // namespace

bool is_flat(const Points3& p) {
  return p.rows() > 0 && p.col(2).maxCoeff() - p.col(2).minCoeff() < 1e-9;
}

std::optional<Grid> detect_grid(const Points3& p) {
  const auto m = static_cast<std::size_t>(p.rows());
  if (!is_flat(p) || m < 4) return std::nullopt;
  Grid g;
  g.xs = distinct(std::vector<double>(p.col(0).data(), p.col(0).data() + m));
  g.ys = distinct(std::vector<double>(p.col(1).data(), p.col(1).data() + m));
  if (g.xs.size() < 2 || g.ys.size() < 2 || g.xs.size() * g.ys.size() != m) return std::nullopt;
  g.row.assign(m, UINT32_MAX);
  auto index_of = [](const std::vector<double>& axis, double v) {
    auto it = std::lower_bound(axis.begin(), axis.end(), v - 1e-6);
    return static_cast<std::size_t>(it - axis.begin());
  };
  for (std::size_t r = 0; r < m; ++r) {
    const auto cell = index_of(g.ys, p(static_cast<Eigen::Index>(r), 1)) * g.xs.size() +
                      index_of(g.xs, p(static_cast<Eigen::Index>(r), 0));
    if (cell >= m || g.row[cell] != UINT32_MAX) return std::nullopt;
    g.row[cell] = static_cast<std::uint32_t>(r);
  }
  return g;
}

double median_step(const std::vector<double>& axis) {
  std::vector<double> d;
  for (std::size_t i = 1; i < axis.size(); ++i) d.push_back(axis[i] - axis[i - 1]);
  return percentile(d, 0.5);
}

double median_spacing(const Points2& p) {
  const Eigen::Index m = p.rows();
  const Eigen::Index stride = std::max<Eigen::Index>(1, m / 500);
  std::vector<double> nearest;
  for (Eigen::Index i = 0; i < m; i += stride) {
    double best = INFINITY;
    for (Eigen::Index j = 0; j < m; ++j)
      if (j != i) best = std::min(best, (p.row(i) - p.row(j)).squaredNorm());
    if (std::isfinite(best)) nearest.push_back(std::sqrt(best));
  }
  return nearest.empty() ? 1.0 : percentile(nearest, 0.5);
}

namespace {

// The `n` smallest (squared distance, row) pairs offered, in a bounded
// max-heap: one pass, no copy of every distance. The order is total, so the
// rows and their order are those a full sort gives.
class SmallestRows {
 public:
  explicit SmallestRows(int n) : n_(static_cast<std::size_t>(std::max(n, 0))) { best_.reserve(n_); }
  bool wants_more() const { return n_ > 0; }
  bool full() const { return best_.size() == n_; }
  double worst() const { return best_.front().first; }
  void offer(double d2, std::uint32_t row) {
    const Entry e{d2, row};
    if (best_.size() < n_) {
      best_.push_back(e);
      std::push_heap(best_.begin(), best_.end());
    } else if (n_ > 0 && e < best_.front()) {
      std::pop_heap(best_.begin(), best_.end());
      best_.back() = e;
      std::push_heap(best_.begin(), best_.end());
    }
  }
  std::vector<std::uint32_t> rows() {
    std::sort_heap(best_.begin(), best_.end());
    std::vector<std::uint32_t> out;
    out.reserve(best_.size());
    for (const auto& e : best_) out.push_back(e.second);
    return out;
  }

 private:
  using Entry = std::pair<double, std::uint32_t>;
  std::size_t n_;
  std::vector<Entry> best_;
};

}  // namespace

std::vector<std::uint32_t> nearest_rows(const Points2& p, const Eigen::RowVector2d& q, int count,
                                        std::optional<std::uint32_t> skip) {
  SmallestRows best(count);
  for (Eigen::Index i = 0; i < p.rows() && best.wants_more(); ++i)
    if (static_cast<std::uint32_t>(i) != skip)
      best.offer((p.row(i) - q).squaredNorm(), static_cast<std::uint32_t>(i));
  return best.rows();
}

NearestRows::NearestRows(const Points2& p, double cell) : p_(p), cell_(cell > 0 ? cell : 1.0) {
  if (p.rows() == 0) {
    origin_.setZero();
    start_.assign(2, 0);
    return;
  }
  origin_ = p.colwise().minCoeff();
  const Eigen::RowVector2d hi = p.colwise().maxCoeff();
  // A bounded table: a layout far wider than its cell gets coarser cells.
  while ((hi(0) - origin_(0)) / cell_ * (hi(1) - origin_(1)) / cell_ > 4.0 * p.rows() + 64)
    cell_ *= 2;
  nx_ = static_cast<std::size_t>(std::floor((hi(0) - origin_(0)) / cell_)) + 1;
  ny_ = static_cast<std::size_t>(std::floor((hi(1) - origin_(1)) / cell_)) + 1;
  std::vector<std::uint32_t> cell_index(static_cast<std::size_t>(p.rows()));
  start_.assign(nx_ * ny_ + 1, 0);
  for (Eigen::Index i = 0; i < p.rows(); ++i) {
    const auto c = cell_of(p(i, 1), origin_(1), ny_) * nx_ + cell_of(p(i, 0), origin_(0), nx_);
    cell_index[static_cast<std::size_t>(i)] = static_cast<std::uint32_t>(c);
    ++start_[c + 1];
  }
  std::partial_sum(start_.begin(), start_.end(), start_.begin());
  rows_.resize(cell_index.size());
  std::vector<std::uint32_t> fill(start_.begin(), start_.end() - 1);
  for (std::size_t i = 0; i < cell_index.size(); ++i)
    rows_[fill[cell_index[i]]++] = static_cast<std::uint32_t>(i);
}

std::size_t NearestRows::cell_of(double v, double origin, std::size_t cells) const {
  // NaN goes to the first cell rather than through an undefined cast.
  const double c = std::floor((v - origin) / cell_);
  if (!(c > 0)) return 0;
  return static_cast<std::size_t>(std::min(c, static_cast<double>(cells - 1)));
}

std::vector<std::uint32_t> NearestRows::operator()(const Eigen::RowVector2d& q, int count,
                                                   std::optional<std::uint32_t> skip) const {
  SmallestRows best(count);
  const auto cx = static_cast<std::ptrdiff_t>(cell_of(q(0), origin_(0), nx_));
  const auto cy = static_cast<std::ptrdiff_t>(cell_of(q(1), origin_(1), ny_));
  const auto nx = static_cast<std::ptrdiff_t>(nx_), ny = static_cast<std::ptrdiff_t>(ny_);
  const std::ptrdiff_t last_ring = std::max({cx, nx - 1 - cx, cy, ny - 1 - cy});
  auto scan = [&](std::ptrdiff_t x, std::ptrdiff_t y) {
    if (x < 0 || y < 0 || x >= nx || y >= ny) return;
    const auto c = static_cast<std::size_t>(y * nx + x);
    for (auto i = start_[c]; i < start_[c + 1]; ++i)
      if (rows_[i] != skip) best.offer((p_.row(rows_[i]) - q).squaredNorm(), rows_[i]);
  };
  for (std::ptrdiff_t r = 0; best.wants_more() && r <= last_ring; ++r) {
    if (r == 0) {
      scan(cx, cy);
    } else {
      for (std::ptrdiff_t x = cx - r; x <= cx + r; ++x) scan(x, cy - r), scan(x, cy + r);
      for (std::ptrdiff_t y = cy - r + 1; y <= cy + r - 1; ++y) scan(cx - r, y), scan(cx + r, y);
    }
    // A row not yet scanned is more than r cells away along x or y; one
    // cell of margin covers the rounding of the cells' edges.
    const double reach = static_cast<double>(r - 1) * cell_;
    if (best.full() && reach > 0 && best.worst() < reach * reach) break;
  }
  return best.rows();
}

Eigen::MatrixXd thin_plate(const Points2& c, const Eigen::MatrixXd& y, const Points2& q) {
  const Eigen::Index l = c.rows();
  auto phi = [](double r2) { return r2 > 0 ? 0.5 * r2 * std::log(r2) : 0.0; };  // r² log r
  Eigen::MatrixXd a = Eigen::MatrixXd::Zero(l + 3, l + 3);
  for (Eigen::Index i = 0; i < l; ++i) {
    for (Eigen::Index j = 0; j < l; ++j) a(i, j) = phi((c.row(i) - c.row(j)).squaredNorm());
    a(i, l) = a(l, i) = 1;
    a(i, l + 1) = a(l + 1, i) = c(i, 0);
    a(i, l + 2) = a(l + 2, i) = c(i, 1);
  }
  Eigen::MatrixXd rhs = Eigen::MatrixXd::Zero(l + 3, y.cols());
  rhs.topRows(l) = y;
  // Rank-revealing: collinear centres leave the plane term undetermined.
  const Eigen::MatrixXd w = a.completeOrthogonalDecomposition().solve(rhs);
  Eigen::MatrixXd basis(q.rows(), l + 3);
  for (Eigen::Index r = 0; r < q.rows(); ++r) {
    for (Eigen::Index i = 0; i < l; ++i) basis(r, i) = phi((q.row(r) - c.row(i)).squaredNorm());
    basis(r, l) = 1;
    basis(r, l + 1) = q(r, 0);
    basis(r, l + 2) = q(r, 1);
  }
  return basis * w;
}

Eigen::MatrixXd spline_through(const Points2& p2, const Eigen::MatrixXd& signals,
                               const std::vector<std::uint32_t>& rows, const Points2& q) {
  Points2 c(static_cast<Eigen::Index>(rows.size()), 2);
  Eigen::MatrixXd y(static_cast<Eigen::Index>(rows.size()), signals.cols());
  for (std::size_t i = 0; i < rows.size(); ++i) {
    c.row(static_cast<Eigen::Index>(i)) = p2.row(rows[i]);
    y.row(static_cast<Eigen::Index>(i)) = signals.row(rows[i]);
  }
  return thin_plate(c, y, q);
}

Lattice bilinear_lattice(const Points3& positions, const Eigen::MatrixXd& signals, const Grid& grid,
                         int f, bool with_references) {
  Lattice out;
  const auto nx = grid.xs.size(), ny = grid.ys.size();
  const double z = positions(0, 2);
  const auto fs = static_cast<std::size_t>(f);
  for (std::size_t v = 0; v <= (ny - 1) * fs; ++v) {
    for (std::size_t u = 0; u <= (nx - 1) * fs; ++u) {
      if (!with_references && u % fs == 0 && v % fs == 0) continue;
      const std::size_t cx = std::min(u / fs, nx - 2), cy = std::min(v / fs, ny - 2);
      const double tx = static_cast<double>(u - cx * fs) / f;
      const double ty = static_cast<double>(v - cy * fs) / f;
      auto at = [&](std::size_t ix, std::size_t iy) {
        return static_cast<Eigen::Index>(grid.row[iy * nx + ix]);
      };
      out.signals.push_back((1 - tx) * (1 - ty) * signals.row(at(cx, cy)) +
                            tx * (1 - ty) * signals.row(at(cx + 1, cy)) +
                            (1 - tx) * ty * signals.row(at(cx, cy + 1)) +
                            tx * ty * signals.row(at(cx + 1, cy + 1)));
      out.pos.emplace_back(grid.xs[cx] + tx * (grid.xs[cx + 1] - grid.xs[cx]),
                           grid.ys[cy] + ty * (grid.ys[cy + 1] - grid.ys[cy]), z);
      const std::size_t ox = (u + fs / 2) / fs, oy = (v + fs / 2) / fs;
      out.owner.push_back(grid.row[std::min(oy, ny - 1) * nx + std::min(ox, nx - 1)]);
    }
  }
  return out;
}

Lattice spline_lattice(const Points3& positions, const Eigen::MatrixXd& signals, double spacing,
                       int f, int local_fit) {
  Lattice out;
  const Points2 p2 = positions.leftCols(2);
  const auto m = static_cast<std::size_t>(p2.rows());
  const double z = positions(0, 2), step = spacing / f;
  const Eigen::RowVector2d lo = p2.colwise().minCoeff(), hi = p2.colwise().maxCoeff();
  const NearestRows nearest(p2, spacing);
  std::vector<std::vector<Eigen::RowVector2d>> by_owner(m);
  for (double y = lo(1); y <= hi(1) + 1e-9; y += step) {
    for (double x = lo(0); x <= hi(0) + 1e-9; x += step) {
      const Eigen::RowVector2d q(x, y);
      const auto near = nearest(q, 1, std::nullopt);
      const double d = (p2.row(near[0]) - q).norm();
      if (d < 1e-6 || d > 0.75 * spacing) continue;
      by_owner[near[0]].push_back(q);
    }
  }
  for (std::uint32_t o = 0; o < m; ++o) {
    if (by_owner[o].empty()) continue;
    Points2 q(static_cast<Eigen::Index>(by_owner[o].size()), 2);
    for (std::size_t i = 0; i < by_owner[o].size(); ++i)
      q.row(static_cast<Eigen::Index>(i)) = by_owner[o][i];
    const Eigen::MatrixXd s =
        spline_through(p2, signals, nearest(p2.row(o), local_fit, std::nullopt), q);
    for (Eigen::Index i = 0; i < q.rows(); ++i) {
      out.pos.emplace_back(q(i, 0), q(i, 1), z);
      out.signals.push_back(s.row(i));
      out.owner.push_back(o);
    }
  }
  return out;
}

}  // namespace landmarc::algorithms::geometry
