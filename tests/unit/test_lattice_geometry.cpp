// The bucketed nearest-reference search gives the brute-force answer (the
// same rows in the same order, ties by row) on layouts that stress it.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "algorithms/lattice_geometry.hpp"

namespace landmarc::algorithms::geometry {
namespace {

Points2 random_layout(std::mt19937& rng, int n, double w, double h) {
  std::uniform_real_distribution<double> x(0, w), y(0, h);
  Points2 p(n, 2);
  for (int i = 0; i < n; ++i) p.row(i) << x(rng), y(rng);
  return p;
}

// A 1 m grid with every seventh node missing, so that many distances tie.
Points2 holed_grid(int nx, int ny) {
  std::vector<Eigen::RowVector2d> kept;
  for (int j = 0; j < ny; ++j)
    for (int i = 0; i < nx; ++i)
      if ((j * nx + i) % 7 != 3) kept.emplace_back(i, j);
  Points2 p(static_cast<Eigen::Index>(kept.size()), 2);
  for (std::size_t i = 0; i < kept.size(); ++i) p.row(static_cast<Eigen::Index>(i)) = kept[i];
  return p;
}

void expect_same_answers(const Points2& p, double cell, std::mt19937& rng) {
  const NearestRows index(p, cell);
  const Eigen::RowVector2d lo = p.colwise().minCoeff(), hi = p.colwise().maxCoeff();
  const Eigen::RowVector2d size = hi - lo;
  // Queries inside, on nodes, and well outside the layout.
  std::uniform_real_distribution<double> u(-0.5, 1.5);
  std::uniform_int_distribution<int> row(0, static_cast<int>(p.rows()) - 1);
  for (int trial = 0; trial < 300; ++trial) {
    Eigen::RowVector2d q =
        trial % 5 == 0 ? Eigen::RowVector2d(p.row(row(rng)))
                       : Eigen::RowVector2d(lo(0) + u(rng) * size(0), lo(1) + u(rng) * size(1));
    if (trial % 17 == 0) q = hi + Eigen::RowVector2d(40, -25);
    for (int count : {1, 4, 16, static_cast<int>(p.rows()) + 3}) {
      const std::optional<std::uint32_t> skip =
          trial % 2 ? std::optional<std::uint32_t>(static_cast<std::uint32_t>(row(rng)))
                    : std::nullopt;
      ASSERT_EQ(index(q, count, skip), nearest_rows(p, q, count, skip))
          << "query (" << q(0) << ", " << q(1) << "), count " << count << ", cell " << cell;
    }
  }
}

TEST(NearestRows, EqualsTheBruteForceOnRandomLayouts) {
  std::mt19937 rng(11);
  expect_same_answers(random_layout(rng, 500, 30, 8), 1.0, rng);
  expect_same_answers(random_layout(rng, 40, 5, 5), 0.3, rng);
}

TEST(NearestRows, EqualsTheBruteForceWithTiesAndHoles) {
  std::mt19937 rng(12);
  expect_same_answers(holed_grid(25, 18), 1.0, rng);
  expect_same_answers(holed_grid(25, 18), 2.5, rng);
}

TEST(NearestRows, EqualsTheBruteForceWhenTheTableIsCoarsened) {
  // Two clusters 1 km apart: 1 m cells over the whole box would be a
  // million cells for 200 rows, so the index widens them.
  std::mt19937 rng(13);
  Points2 p = random_layout(rng, 200, 10, 10);
  for (Eigen::Index i = 100; i < 200; ++i) p.row(i) += Eigen::RowVector2d(1000, 1000);
  expect_same_answers(p, 1.0, rng);
}

TEST(NearestRows, OneRowAndEveryRowSkipped) {
  Points2 p(1, 2);
  p << 2, 3;
  const NearestRows index(p, 1.0);
  EXPECT_EQ(index({0, 0}, 4, std::nullopt), std::vector<std::uint32_t>{0});
  EXPECT_TRUE(index({0, 0}, 4, 0u).empty());
  EXPECT_TRUE(index({0, 0}, 0, std::nullopt).empty());
  // A query without a position still finds the one row (no undefined cast).
  EXPECT_EQ(index({NAN, 1}, 1, std::nullopt), std::vector<std::uint32_t>{0});
}

}  // namespace
}  // namespace landmarc::algorithms::geometry
