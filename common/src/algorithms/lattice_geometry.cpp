// Geometry of reference-tag layouts (lattice_geometry.hpp).
#include "lattice_geometry.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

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

std::vector<std::uint32_t> nearest_rows(const Points2& p, const Eigen::RowVector2d& q, int count,
                                        std::optional<std::uint32_t> skip) {
  std::vector<std::pair<double, std::uint32_t>> d;
  d.reserve(static_cast<std::size_t>(p.rows()));
  for (Eigen::Index i = 0; i < p.rows(); ++i)
    if (static_cast<std::uint32_t>(i) != skip)
      d.emplace_back((p.row(i) - q).squaredNorm(), static_cast<std::uint32_t>(i));
  const auto n = std::min<std::size_t>(static_cast<std::size_t>(count), d.size());
  std::partial_sort(d.begin(), d.begin() + static_cast<std::ptrdiff_t>(n), d.end());
  std::vector<std::uint32_t> out;
  for (std::size_t i = 0; i < n; ++i) out.push_back(d[i].second);
  return out;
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
  std::vector<std::vector<Eigen::RowVector2d>> by_owner(m);
  for (double y = lo(1); y <= hi(1) + 1e-9; y += step) {
    for (double x = lo(0); x <= hi(0) + 1e-9; x += step) {
      const Eigen::RowVector2d q(x, y);
      const auto near = nearest_rows(p2, q, 1, std::nullopt);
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
        spline_through(p2, signals, nearest_rows(p2, p2.row(o), local_fit, std::nullopt), q);
    for (Eigen::Index i = 0; i < q.rows(); ++i) {
      out.pos.emplace_back(q(i, 0), q(i, 1), z);
      out.signals.push_back(s.row(i));
      out.owner.push_back(o);
    }
  }
  return out;
}

}  // namespace landmarc::algorithms::geometry
