#pragma once
// Synthetic but physically shaped locator workloads for benchmarks: readers
// and reference tags on grids, log-distance path loss plus a smooth,
// spatially correlated offset per reader (as walls and furniture give), and
// a little independent noise for the tracking tags.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <random>

#include "landmarc/signals.hpp"

namespace landmarc::bench {

struct Workload {
  ReferenceSet refs;        // m x n signals, positions
  Eigen::MatrixXd queries;  // n x q tracking-tag vectors
};

inline Workload make_workload(int refs_side, int readers_x, int readers_y, double size_m,
                              int queries, std::uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::normal_distribution<double> noise(0.0, 2.0);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const int m = refs_side * refs_side, n = readers_x * readers_y;
  std::vector<Eigen::Vector2d> readers;
  for (int i = 0; i < readers_x; ++i)
    for (int j = 0; j < readers_y; ++j)
      readers.emplace_back((i + 0.5) * size_m / readers_x, (j + 0.5) * size_m / readers_y);
  // Per-reader shadowing field: a few random plane waves, ~4 dB, ~3-8 m scale.
  struct Wave {
    double kx, ky, phase, amp;
  };
  std::vector<std::vector<Wave>> field(static_cast<std::size_t>(n));
  for (auto& waves : field)
    for (int w = 0; w < 6; ++w) {
      const double len = 3 + 5 * unit(rng), ang = 2 * M_PI * unit(rng);
      waves.push_back({std::cos(ang) * 2 * M_PI / len, std::sin(ang) * 2 * M_PI / len,
                       2 * M_PI * unit(rng), 4.0 / std::sqrt(6.0)});
    }
  auto rssi = [&](int r, Eigen::Vector2d p) {
    const double d = std::max(0.5, (p - readers[static_cast<std::size_t>(r)]).norm());
    double v = -40.0 - 10.0 * 2.2 * std::log10(d);
    for (const auto& w : field[static_cast<std::size_t>(r)])
      v += w.amp * std::sin(w.kx * p.x() + w.ky * p.y() + w.phase);
    return std::max(v, -110.0);
  };
  Workload wl;
  wl.refs.signals.resize(m, n);
  wl.refs.positions.resize(m, 3);
  const double spacing = size_m / refs_side;
  for (int a = 0; a < refs_side; ++a)
    for (int b = 0; b < refs_side; ++b) {
      const int j = a * refs_side + b;
      Eigen::Vector2d p((a + 0.5) * spacing, (b + 0.5) * spacing);
      wl.refs.positions.row(j) << p.x(), p.y(), 0.0;
      for (int r = 0; r < n; ++r) wl.refs.signals(j, r) = rssi(r, p) + 0.5 * noise(rng);
      wl.refs.site_index.push_back(static_cast<std::uint32_t>(j));
    }
  wl.queries.resize(n, queries);
  for (int q = 0; q < queries; ++q) {
    Eigen::Vector2d p(size_m * unit(rng), size_m * unit(rng));
    for (int r = 0; r < n; ++r) wl.queries(r, q) = rssi(r, p) + noise(rng);
  }
  return wl;
}

// The paper's testbed: 4 readers, 16 reference tags 1 m apart in a 4 m square.
inline Workload paper_workload(int queries) { return make_workload(4, 2, 2, 4.0, queries, 1); }
// A large site: 10,000 reference tags on a 1 m grid, 32 readers (8 x 4).
inline Workload large_workload(int queries) { return make_workload(100, 8, 4, 100.0, queries, 2); }

}  // namespace landmarc::bench
