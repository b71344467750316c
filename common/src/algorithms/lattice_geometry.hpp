#pragma once
// Geometry of reference-tag layouts shared by the lattice algorithms (virtual
// references, the lattice posterior): grid detection, spacing, nearest
// references, and the thin-plate spline that fills a signal map off a grid.

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <vector>

namespace landmarc::algorithms::geometry {

using Points2 = Eigen::Matrix<double, Eigen::Dynamic, 2>;
using Points3 = Eigen::Matrix<double, Eigen::Dynamic, 3>;

// All references at one height.
bool is_flat(const Points3& p);

// Rectangular grid of the references in x, y: every (x, y) pair present once.
struct Grid {
  std::vector<double> xs, ys;
  std::vector<std::uint32_t> row;  // iy * xs.size() + ix -> reference row
};
std::optional<Grid> detect_grid(const Points3& p);

// Median gap between consecutive values of a sorted axis.
double median_step(const std::vector<double>& axis);

// Median distance from a reference to its nearest other reference (a sample
// of at most 500 references on large sites).
double median_spacing(const Points2& p);

// Indices of the `count` rows of p nearest to q (excluding `skip`).
std::vector<std::uint32_t> nearest_rows(const Points2& p, const Eigen::RowVector2d& q, int count,
                                        std::optional<std::uint32_t> skip);

// The same answers as nearest_rows, from buckets of a square cell searched
// ring by ring outwards: for the many queries of a calibration over a large
// site. `p` must outlive it.
class NearestRows {
 public:
  NearestRows(const Points2& p, double cell);
  std::vector<std::uint32_t> operator()(const Eigen::RowVector2d& q, int count,
                                        std::optional<std::uint32_t> skip) const;

 private:
  std::size_t cell_of(double v, double origin, std::size_t cells) const;

  const Points2& p_;
  double cell_;
  Eigen::RowVector2d origin_;
  std::size_t nx_ = 1, ny_ = 1;
  std::vector<std::uint32_t> start_, rows_;  // rows by cell (y-major), CSR
};

// Thin-plate spline through values y (points x readers) at centres c,
// evaluated at q: the smooth interpolator for references off a grid.
Eigen::MatrixXd thin_plate(const Points2& c, const Eigen::MatrixXd& y, const Points2& q);

// The thin-plate spline through the references `rows` (of positions p2 and
// signals, references x readers), evaluated at q.
Eigen::MatrixXd spline_through(const Points2& p2, const Eigen::MatrixXd& signals,
                               const std::vector<std::uint32_t>& rows, const Points2& q);

// Points of a lattice over a reference layout, each reader's map
// interpolated there, and the real reference each belongs to (its nearest).
struct Lattice {
  std::vector<Eigen::RowVector3d> pos;
  std::vector<Eigen::RowVectorXd> signals;
  std::vector<std::uint32_t> owner;
};

// A rectangular grid's cells cut into f x f, bilinear in each cell; with
// `with_references` the grid's own nodes too (their values are the
// references').
Lattice bilinear_lattice(const Points3& positions, const Eigen::MatrixXd& signals, const Grid& grid,
                         int f, bool with_references);

// Off a grid: a lattice of step spacing / f over the references' bounding
// box, kept within 0.75 spacing of a reference (and off the references
// themselves), each point filled by a spline through the `local_fit`
// references nearest its owner. The references must lie in one plane.
Lattice spline_lattice(const Points3& positions, const Eigen::MatrixXd& signals, double spacing,
                       int f, int local_fit);

}  // namespace landmarc::algorithms::geometry
