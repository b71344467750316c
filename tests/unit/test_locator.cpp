// LANDMARC semantics of CONTRACT section 5, on hand-computed cases and
// against a naive reference implementation.
#include <gtest/gtest.h>

#include <atomic>

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <numeric>
#include <random>

#include "landmarc/locator.hpp"
#include "landmarc/offline.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc {
namespace {

// Four reference tags on a 2 m square, two readers; θ chosen by hand.
//   A(0,0) θ=(1,1)  B(2,0) θ=(3,1)  C(0,2) θ=(1,3)  D(2,2) θ=(3,3)
struct Square {
  Site site;
  ReferenceSet refs;
};

Square square(const std::vector<std::string>& order = {"A", "B", "C", "D"}) {
  const std::map<std::string, std::pair<Vec3, Eigen::Vector2d>> all = {
      {"A", {Vec3(0, 0, 0), Eigen::Vector2d(1, 1)}}, {"B", {Vec3(2, 0, 0), Eigen::Vector2d(3, 1)}},
      {"C", {Vec3(0, 2, 0), Eigen::Vector2d(1, 3)}}, {"D", {Vec3(2, 2, 0), Eigen::Vector2d(3, 3)}},
      {"E", {Vec3(4, 4, 0), Eigen::Vector2d(1, 1)}},
  };
  Square sq;
  sq.site.readers = {{"R1", std::nullopt}, {"R2", std::nullopt}};
  for (const auto& id : order) sq.site.reference_tags.push_back({id, all.at(id).first, {}, 0});
  sq.site.index();
  CalibrationTable cal(sq.site);
  for (std::uint32_t j = 0; j < order.size(); ++j) cal.set(j, all.at(order[j]).second);
  sq.refs = cal.candidates();
  return sq;
}

std::vector<std::string> neighbor_ids(const Location& loc, const Site& site) {
  std::vector<std::string> ids;
  for (int i = 0; i < loc.count; ++i) ids.push_back(site.reference_tags[loc.neighbors[i]].id);
  return ids;
}

TEST(Locator, InverseSquareWeightsByHand) {
  auto sq = square();
  LandmarcLocator locator(3, sq.refs);
  // S=(2,1): E_A = E_B = 1, E_C = E_D = sqrt(5); weights 1, 1, 1/5.
  auto loc = locator.locate(Eigen::Vector2d(2, 1));
  EXPECT_EQ(neighbor_ids(loc, sq.site), (std::vector<std::string>{"A", "B", "C"}));
  EXPECT_DOUBLE_EQ(loc.distances[2], std::sqrt(5.0));
  EXPECT_NEAR(loc.position.x(), 2.0 / 2.2, 1e-12);
  EXPECT_NEAR(loc.position.y(), 0.4 / 2.2, 1e-12);
  EXPECT_EQ(loc.position.z(), 0.0);
}

TEST(Locator, TiesBrokenBySiteOrder) {
  // Same geometry, site lists D, B, C, A: among equal E the earlier-listed wins.
  auto sq = square({"D", "B", "C", "A"});
  LandmarcLocator locator(3, sq.refs);
  auto loc = locator.locate(Eigen::Vector2d(2, 1));
  EXPECT_EQ(neighbor_ids(loc, sq.site), (std::vector<std::string>{"B", "A", "D"}));
  // S at the centre: all four at E = sqrt(2); k = 2 takes the first two listed.
  LandmarcLocator two(2, sq.refs);
  auto centre = two.locate(Eigen::Vector2d(2, 2));
  EXPECT_EQ(neighbor_ids(centre, sq.site), (std::vector<std::string>{"D", "B"}));
  EXPECT_NEAR(centre.position.x(), 2.0, 1e-12);
  EXPECT_NEAR(centre.position.y(), 1.0, 1e-12);
}

TEST(Locator, ExactMatchTakesPlainMeanOfExactMatches) {
  auto sq = square({"A", "B", "C", "D", "E"});  // E has the same θ as A
  LandmarcLocator locator(4, sq.refs);
  auto loc = locator.locate(Eigen::Vector2d(1, 1));
  EXPECT_EQ(neighbor_ids(loc, sq.site), (std::vector<std::string>{"A", "E", "B", "C"}));
  EXPECT_EQ(loc.distances[0], 0.0);
  EXPECT_EQ(loc.position, Vec3(2, 2, 0));  // mean of A(0,0) and E(4,4), others ignored
  auto single = square();
  auto one = LandmarcLocator(4, single.refs).locate(Eigen::Vector2d(3, 3));
  EXPECT_EQ(one.position, Vec3(2, 2, 0));  // D alone
}

TEST(Locator, FewerCandidatesThanK) {
  auto sq = square({"A", "B"});
  LandmarcLocator locator(4, sq.refs);
  auto loc = locator.locate(Eigen::Vector2d(1.5, 1));
  EXPECT_EQ(loc.count, 2);
  // E_A = 0.5, E_B = 1.5: weights 4 and 4/9.
  EXPECT_NEAR(loc.position.x(), (2 * 4.0 / 9) / (4 + 4.0 / 9), 1e-12);
}

TEST(Locator, NoCandidatesGivesNoNeighbours) {
  Site site;
  site.readers = {{"R", std::nullopt}};
  site.reference_tags = {{"A", Vec3(1, 1, 0), {}, 0}};
  site.index();
  CalibrationTable cal(site);  // A never heard
  LandmarcLocator locator(4, cal.candidates());
  EXPECT_EQ(locator.locate(Eigen::VectorXd::Constant(1, 3.0)).count, 0);
}

// A site whose readings are built by hand through the whole offline path.
Site line_site() {
  return parse_site(R"({"signal":"POWER_LEVEL","readers":[{"id":"R1"},{"id":"R2"},{"id":"R3"}],
    "reference_tags":[{"id":"A","position":{"x":0,"y":0}},{"id":"B","position":{"x":4,"y":0}},
                      {"id":"C","position":{"x":8,"y":0}}],
    "tracking_tags":[{"id":"T"}],"locator":{"k":2}})",
                    "line.json");
}

TEST(Offline, ReaderThatDidNotHearUsesMissingValue) {
  Site site = line_site();
  TagTable tags(site);
  const auto A = 0u, B = 1u, C = 2u, T = 3u;
  std::vector<Reading> r = {
      {0, 0, A, 1}, {0, 1, A, 5}, {0, 2, A, 9},  // A: (1,5,9) - R3 heard it at 9 explicitly
      {0, 0, B, 5}, {0, 1, B, 1}, {0, 2, B, 5},  // B: (5,1,5)
      {0, 0, C, 8}, {0, 1, C, 5},                // C: (8,5,missing=9)
      {0, 0, T, 2}, {1, 0, T, 2}, {0, 1, T, 5},  // T: (2,5,missing=9), R1 mean of two
  };
  auto est = locate_readings(r, site, tags, {std::nullopt, 2});
  ASSERT_EQ(est.size(), 1u);
  EXPECT_EQ(est[0].tag_id, "T");
  EXPECT_EQ(est[0].window_start_s, 0.0);
  // E_A = 1, E_C = 6, E_B = sqrt(9+16+16): neighbours A then C.
  EXPECT_EQ(est[0].neighbors, (std::vector<std::string>{"A", "C"}));
  const double wa = 1.0, wc = 1.0 / 36;
  EXPECT_NEAR(est[0].position.x(), 8 * wc / (wa + wc), 1e-12);
}

TEST(Offline, CalibrationCarriedForwardAcrossWindows) {
  Site site = line_site();
  TagTable tags(site);
  const auto A = 0u, B = 1u, C = 2u, T = 3u;
  std::vector<Reading> r = {
      // Window 0 [0,10): every reference heard.
      {1, 0, A, 1},
      {1, 1, A, 1},
      {1, 2, A, 1},
      {2, 0, B, 4},
      {2, 1, B, 4},
      {2, 2, B, 4},
      {3, 0, C, 8},
      {3, 1, C, 8},
      {3, 2, C, 8},
      // Window 1 [10,20): only A heard again, now with (7,7,7); T at (6,6,6).
      {12, 0, A, 7},
      {12, 1, A, 7},
      {12, 2, A, 7},
      {15, 0, T, 6},
      {15, 1, T, 6},
      {15, 2, T, 6},
      // Window 3 [30,40): nothing but T; all θ carried from earlier windows.
      {35, 0, T, 4},
      {35, 1, T, 4},
      {35, 2, T, 4},
  };
  auto est = locate_readings(r, site, tags, {10.0, 2});
  ASSERT_EQ(est.size(), 2u);
  EXPECT_EQ(est[0].window_start_s, 10.0);
  // θ: A=(7,7,7) from window 1, B=(4,..) and C=(8,..) from window 0.
  // E_A = sqrt3, E_C = 2 sqrt3, E_B = 2 sqrt3 -> A, then B (site order) tied with C.
  EXPECT_EQ(est[0].neighbors, (std::vector<std::string>{"A", "B"}));
  const double wa = 1.0 / 3, wb = 1.0 / 12;
  EXPECT_NEAR(est[0].position.x(), (0 * wa + 4 * wb) / (wa + wb), 1e-12);
  EXPECT_EQ(est[1].window_start_s, 30.0);
  EXPECT_EQ(est[1].neighbors.front(), "B");  // exact match with B's carried θ
  EXPECT_EQ(est[1].position, Vec3(4, 0, 0));
}

TEST(Offline, NoEstimateBeforeAnyReferenceWasHeard) {
  Site site = line_site();
  TagTable tags(site);
  std::vector<Reading> r = {{0, 0, 3, 2}, {25, 0, 0, 1}, {26, 0, 3, 2}};
  auto est = locate_readings(r, site, tags, {10.0, 2});
  ASSERT_EQ(est.size(), 1u);
  EXPECT_EQ(est[0].window_start_s, 20.0);
  EXPECT_EQ(est[0].neighbors, (std::vector<std::string>{"A"}));
}

TEST(Offline, NegativeTimesFallInTheirWindow) {
  Site site = line_site();
  TagTable tags(site);
  std::vector<Reading> r = {{-0.5, 0, 0, 1}, {-0.25, 0, 3, 1}, {0.0, 0, 3, 1}};
  auto est = locate_readings(r, site, tags, {1.0, 2});
  ASSERT_EQ(est.size(), 2u);
  EXPECT_EQ(est[0].window_start_s, -1.0);
  EXPECT_EQ(est[1].window_start_s, 0.0);
  auto whole = locate_readings(r, site, tags, {std::nullopt, 2});
  ASSERT_EQ(whole.size(), 1u);
  EXPECT_EQ(whole[0].window_start_s, -0.5);  // earliest reading
}

TEST(Offline, TimesWithoutAWindowNumberAreSkippedAndCounted) {
  Site site = line_site();
  TagTable tags(site);
  const auto A = 0u, T = 3u;
  // 1e308 / 1 s and -1e300 / 1 s are far outside int64: no window holds them.
  std::vector<Reading> r = {{0.5, 0, A, 1}, {1e308, 0, T, 1}, {-1e300, 0, T, 1}, {0.6, 0, T, 2}};
  std::size_t out_of_range = 99;
  const auto windows =
      window_signals(r, site.reader_count(), site.missing_value, 1.0, &out_of_range);
  EXPECT_EQ(out_of_range, 2u);
  ASSERT_EQ(windows.size(), 1u);
  EXPECT_EQ(windows[0].index, 0);
  EXPECT_EQ(windows[0].vectors(0, 1), 2.0);  // T's only counted reading
  const auto est = locate_readings(r, site, tags, {1.0, 2});
  ASSERT_EQ(est.size(), 1u);
  EXPECT_EQ(est[0].window_start_s, 0.0);
  EXPECT_EQ(est[0].neighbors, (std::vector<std::string>{"A"}));
}

TEST(Offline, WindowIndexIsCheckedAtTheLimits) {
  EXPECT_EQ(window_index(-0.5, 1.0), -1);
  EXPECT_EQ(window_index(0x1p53, 1.0), kMaxWindowIndex);
  EXPECT_EQ(window_index(-0x1p53, 1.0), -kMaxWindowIndex);
  EXPECT_EQ(window_index(0x1p54, 1.0), std::nullopt);
  EXPECT_EQ(window_index(1e300, 1e-300), std::nullopt);  // the quotient overflows to inf
  EXPECT_EQ(window_index(std::nan(""), 1.0), std::nullopt);
  EXPECT_EQ(window_index(1e15, 3600.0), 277777777777);
}

// Window means straight from CONTRACT 5.1-5.2: per window, per tag, per
// reader, the readings summed in file order.
std::vector<WindowSignals> naive_windows(const std::vector<Reading>& readings, std::size_t readers,
                                         double missing, std::optional<double> window_s) {
  std::map<std::int64_t, std::map<std::uint32_t, std::vector<std::pair<double, int>>>> sums;
  double earliest = INFINITY;
  for (const auto& r : readings) {
    std::int64_t j = 0;
    if (window_s) {
      const auto index = window_index(r.time_s, *window_s);
      if (!index) continue;
      j = *index;
    }
    earliest = std::min(earliest, r.time_s);
    auto& cells = sums[j][r.tag];
    if (cells.empty()) cells.assign(readers, {0.0, 0});
    cells[r.reader].first += r.value;
    ++cells[r.reader].second;
  }
  std::vector<WindowSignals> out;
  for (const auto& [j, tags] : sums) {
    WindowSignals w;
    w.index = j;
    w.start_s = window_s ? static_cast<double>(j) * *window_s : earliest;
    w.vectors.resize(static_cast<Eigen::Index>(readers), static_cast<Eigen::Index>(tags.size()));
    for (const auto& [tag, cells] : tags) {
      const auto c = static_cast<Eigen::Index>(w.tags.size());
      w.tags.push_back(tag);
      for (std::size_t r = 0; r < readers; ++r)
        w.vectors(static_cast<Eigen::Index>(r), c) =
            cells[r].second ? cells[r].first / cells[r].second : missing;
    }
    out.push_back(std::move(w));
  }
  return out;
}

void expect_same_windows(const std::vector<WindowSignals>& got,
                         const std::vector<WindowSignals>& want) {
  ASSERT_EQ(got.size(), want.size());
  for (std::size_t i = 0; i < got.size(); ++i) {
    EXPECT_EQ(got[i].index, want[i].index);
    EXPECT_EQ(got[i].start_s, want[i].start_s);
    EXPECT_EQ(got[i].tags, want[i].tags);
    ASSERT_EQ(got[i].vectors.cols(), want[i].vectors.cols());
    // Bit for bit: the same sums in the same order.
    EXPECT_TRUE((got[i].vectors.array() == want[i].vectors.array()).all()) << "window " << i;
  }
}

TEST(Offline, WindowMeansEqualTheNaiveSumsInAndOutOfTimeOrder) {
  std::mt19937 rng(7);
  std::uniform_int_distribution<std::uint32_t> tag(0, 40), reader(0, 4);
  std::uniform_real_distribution<double> time(-3.0, 9.0), value(-90.0, -40.0);
  std::vector<Reading> readings;
  for (int i = 0; i < 3000; ++i) readings.push_back({time(rng), reader(rng), tag(rng), value(rng)});
  readings.push_back({1e300, 0, 5, -50.0});  // no window number
  const std::size_t readers = 5;
  for (const bool sorted : {false, true}) {
    if (sorted)
      std::stable_sort(readings.begin(), readings.end(),
                       [](const Reading& a, const Reading& b) { return a.time_s < b.time_s; });
    for (const std::optional<double> window :
         {std::optional<double>{}, std::optional{1.0}, std::optional{0.25}, std::optional{100.0}}) {
      SCOPED_TRACE(testing::Message() << "sorted " << sorted << " window " << window.value_or(0.0));
      std::size_t out_of_range = 0;
      const auto got = window_signals(readings, readers, -110.0, window, &out_of_range);
      expect_same_windows(got, naive_windows(readings, readers, -110.0, window));
      EXPECT_EQ(out_of_range, window ? 1u : 0u);
    }
  }
}

TEST(Offline, AccumulatorStartsEachWindowEmpty) {
  SignalAccumulator acc(2, -110.0);
  acc.add(7, 0, -50.0);
  acc.add(3, 1, -60.0);
  acc.add(7, 0, -52.0);
  EXPECT_EQ(acc.tag_count(), 2u);
  const auto first = acc.take(0, 0.0);
  EXPECT_TRUE(acc.empty());
  EXPECT_EQ(first.tags, (std::vector<std::uint32_t>{3, 7}));
  EXPECT_EQ(first.vectors(0, 1), -51.0);
  EXPECT_EQ(first.vectors(1, 1), -110.0);
  EXPECT_EQ(first.vectors(1, 0), -60.0);
  acc.add(7, 1, -40.0);
  const auto second = acc.take(1, 1.0);
  EXPECT_EQ(second.tags, (std::vector<std::uint32_t>{7}));
  EXPECT_EQ(second.vectors(0, 0), -110.0);  // nothing left over from the first window
  EXPECT_EQ(second.vectors(1, 0), -40.0);
}

// Straight from the contract's wording: every E, a full sort by (E, site order).
Location naive(const ReferenceSet& refs, const Eigen::VectorXd& s, int k) {
  std::vector<std::pair<double, std::size_t>> e;
  for (Eigen::Index j = 0; j < refs.signals.rows(); ++j)
    e.emplace_back(std::sqrt((refs.signals.row(j).transpose() - s).squaredNorm()), j);
  std::sort(e.begin(), e.end());
  Location loc;
  loc.count = std::min<int>(k, static_cast<int>(e.size()));
  std::vector<Vec3> zero;
  double total = 0;
  Vec3 sum = Vec3::Zero();
  for (int i = 0; i < loc.count; ++i) {
    loc.neighbors[i] = refs.site_index[e[i].second];
    loc.distances[i] = e[i].first;
    Vec3 p = refs.positions.row(static_cast<Eigen::Index>(e[i].second)).transpose();
    if (e[i].first == 0) zero.push_back(p);
    total += 1 / (e[i].first * e[i].first);
    sum += p / (e[i].first * e[i].first);
  }
  if (!zero.empty()) {
    loc.position = std::accumulate(zero.begin(), zero.end(), Vec3(Vec3::Zero())) / zero.size();
  } else {
    loc.position = sum / total;
  }
  return loc;
}

TEST(Locator, AgreesWithNaiveImplementationOnTieHeavyData) {
  // Integer power levels 1..8 make ties and exact matches common; 700
  // references span more than one internal block.
  std::mt19937_64 rng(42);
  std::uniform_int_distribution<int> level(1, 8);
  std::uniform_real_distribution<double> coord(0, 30);
  for (int readers : {1, 3, 4, 8}) {
    ReferenceSet refs;
    const int m = 700;
    refs.signals.resize(m, readers);
    refs.positions.resize(m, 3);
    for (int j = 0; j < m; ++j) {
      for (int i = 0; i < readers; ++i) refs.signals(j, i) = level(rng);
      refs.positions.row(j) << coord(rng), coord(rng), 0;
      refs.site_index.push_back(static_cast<std::uint32_t>(j * 2));  // not the identity
    }
    for (int k : {1, 4, 7}) {
      LandmarcLocator locator(k, refs);
      Eigen::MatrixXd batch(readers, 150);
      for (int t = 0; t < batch.cols(); ++t)
        for (int i = 0; i < readers; ++i) batch(i, t) = level(rng) + (t % 3 == 0 ? 0.5 : 0.0);
      std::vector<Location> got(static_cast<std::size_t>(batch.cols()));
      locator.locate_batch(batch, got);
      for (int t = 0; t < batch.cols(); ++t) {
        const auto want = naive(refs, batch.col(t), k);
        const auto one = locator.locate(batch.col(t));
        ASSERT_EQ(got[t].count, want.count);
        for (int i = 0; i < want.count; ++i) {
          ASSERT_EQ(got[t].neighbors[i], want.neighbors[i]) << "readers " << readers << " k " << k;
          ASSERT_EQ(one.neighbors[i], want.neighbors[i]);
        }
        ASSERT_LE((got[t].position - want.position).norm(), 1e-9);
        ASSERT_EQ(got[t].position, one.position);
      }
    }
  }
}

// Both ways of finding the chunk minima: the fused kernel where the build
// has AVX-512 (else the product again), and the float matrix product.
constexpr LandmarcLocator::Screening kScreenings[] = {LandmarcLocator::Screening::Best,
                                                      LandmarcLocator::Screening::Product};

// The screened batch path (many readers and references: a float32 pass under
// an error bound, then exact distances) against one tag at a time on the
// direct double path, bit for bit, on data full of ties: integer dBm, one
// reader in five unheard (a far-away missing value), tags that copy a
// reference or sit half a dB from one.
TEST(Locator, ScreenedBatchEqualsDirectOnTiesAndMissingReaders) {
  std::mt19937_64 rng(17);
  std::uniform_int_distribution<int> dbm(-95, -40);
  std::bernoulli_distribution unheard(0.2);
  for (int readers : {8, 36}) {
    ReferenceSet refs;
    const int m = 3000;
    refs.signals.resize(m, readers);
    refs.positions.resize(m, 3);
    for (int j = 0; j < m; ++j) {
      for (int i = 0; i < readers; ++i) refs.signals(j, i) = unheard(rng) ? -150.0 : dbm(rng);
      refs.positions.row(j) << j % 60, j / 60, 0;
      refs.site_index.push_back(static_cast<std::uint32_t>(j));
    }
    for (int k : {1, 4, 9})
      for (const auto screening : kScreenings) {
        LandmarcLocator locator(k, refs, screening);
        Eigen::MatrixXd batch(readers, 400);
        for (int t = 0; t < batch.cols(); ++t) {
          const int copy = static_cast<int>(rng() % m);
          for (int i = 0; i < readers; ++i)
            batch(i, t) = t % 4 == 0     ? refs.signals(copy, i)
                          : t % 4 == 1   ? refs.signals(copy, i) + (i == 0 ? 0.5 : 0.0)
                          : unheard(rng) ? -150.0
                                         : dbm(rng);
        }
        std::vector<Location> got(static_cast<std::size_t>(batch.cols()));
        locator.locate_batch(batch, got);
        for (int t = 0; t < batch.cols(); ++t) {
          const auto one = locator.locate(batch.col(t));
          ASSERT_EQ(got[t].count, one.count);
          ASSERT_EQ(got[t].neighbors, one.neighbors)
              << "readers " << readers << " k " << k << " tag " << t << " screening "
              << static_cast<int>(screening);
          ASSERT_EQ(got[t].distances, one.distances);
          ASSERT_EQ(got[t].position, one.position);
        }
      }
  }
}

// The screened batch on a smooth radio map (path loss from 36 readers plus
// noise, as a floor gives): the k nearest sit close together in one or two
// chunks of the site order and many references are nearly as close, so the
// chunk limits are tested where they are tight. 5,003 references: several
// screening blocks and a last chunk padded past the end. k up to kMaxK.
TEST(Locator, ScreenedBatchEqualsDirectOnASmoothRadioMap) {
  std::mt19937_64 rng(23);
  std::normal_distribution<double> noise(0.0, 2.0);
  const int side = 6, readers = side * side, m = 5003;
  auto rssi = [&](int r, double x, double y) {
    const double rx = (r % side + 0.5) * 10, ry = (r / side + 0.5) * 10;
    return -40.0 - 22.0 * std::log10(std::max(0.5, std::hypot(x - rx, y - ry)));
  };
  ReferenceSet refs;
  refs.signals.resize(m, readers);
  refs.positions.resize(m, 3);
  for (int j = 0; j < m; ++j) {
    const double x = (j % 71) * 60.0 / 71, y = (j / 71) * 60.0 / 71;
    for (int i = 0; i < readers; ++i) refs.signals(j, i) = rssi(i, x, y) + 0.5 * noise(rng);
    refs.positions.row(j) << x, y, 0;
    refs.site_index.push_back(static_cast<std::uint32_t>(j));
  }
  std::uniform_real_distribution<double> coord(0, 60);
  Eigen::MatrixXd batch(readers, 300);
  for (int t = 0; t < batch.cols(); ++t) {
    const double x = coord(rng), y = coord(rng);
    for (int i = 0; i < readers; ++i) batch(i, t) = rssi(i, x, y) + noise(rng);
  }
  for (int k : {1, 4, kMaxK})
    for (const auto screening : kScreenings) {
      LandmarcLocator locator(k, refs, screening);
      std::vector<Location> got(static_cast<std::size_t>(batch.cols()));
      locator.locate_batch(batch, got);
      for (int t = 0; t < batch.cols(); ++t) {
        const auto one = locator.locate(batch.col(t));
        ASSERT_EQ(got[t].count, k);
        ASSERT_EQ(got[t].neighbors, one.neighbors)
            << "k " << k << " tag " << t << " screening " << static_cast<int>(screening);
        ASSERT_EQ(got[t].distances, one.distances);
        ASSERT_EQ(got[t].position, one.position);
      }
    }
}

// Vectors the float pass cannot hold (not finite, or beyond float's range)
// take the direct path, in a batch and in the references, with the same
// answers as one tag at a time.
TEST(Locator, ScreenedBatchHandsVectorsOutOfFloatRangeToTheDirectPath) {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> dbm(-95, -40);
  const int readers = 12, m = 1500;
  ReferenceSet refs;
  refs.signals.resize(m, readers);
  refs.positions.resize(m, 3);
  for (int j = 0; j < m; ++j) {
    for (int i = 0; i < readers; ++i) refs.signals(j, i) = dbm(rng);
    refs.positions.row(j) << j % 30, j / 30, 0;
    refs.site_index.push_back(static_cast<std::uint32_t>(j));
  }
  Eigen::MatrixXd batch(readers, 70);
  for (int t = 0; t < batch.cols(); ++t)
    for (int i = 0; i < readers; ++i) batch(i, t) = dbm(rng);
  batch(3, 5) = std::numeric_limits<double>::quiet_NaN();
  batch(0, 6) = 1e300;
  batch(7, 7) = -std::numeric_limits<double>::infinity();
  batch(2, 8) = 1e20;
  auto check = [&](const ReferenceSet& set, LandmarcLocator::Screening screening) {
    LandmarcLocator locator(4, set, screening);
    std::vector<Location> got(static_cast<std::size_t>(batch.cols()));
    locator.locate_batch(batch, got);
    for (int t = 0; t < batch.cols(); ++t) {
      const auto one = locator.locate(batch.col(t));
      ASSERT_EQ(got[t].count, one.count) << "tag " << t;
      for (int i = 0; i < one.count; ++i) {
        ASSERT_EQ(got[t].neighbors[i], one.neighbors[i]) << "tag " << t;
        ASSERT_EQ(got[t].distances[i], one.distances[i]) << "tag " << t;
      }
      if (one.count > 0 && one.position.allFinite()) {
        ASSERT_EQ(got[t].position, one.position);
      }
    }
  };
  ReferenceSet odd = refs;  // one reference beyond float's range: no float pass at all
  odd.signals(100, 4) = 1e200;
  for (const auto screening : kScreenings) {
    check(refs, screening);
    check(odd, screening);
  }
}

// The threaded batch gives the single-threaded batch's answers bit for bit,
// on both internal paths (direct for few readers, screened for many), with
// batch sizes that do not divide into the pool's groups.
TEST(Locator, ThreadedBatchIsBitIdentical) {
  std::mt19937_64 rng(9);
  std::normal_distribution<double> rssi(-70, 8);
  WorkerPool pool(3);
  for (int readers : {4, 16}) {
    ReferenceSet refs;
    const int m = 1200;
    refs.signals.resize(m, readers);
    refs.positions.resize(m, 3);
    for (int j = 0; j < m; ++j) {
      for (int i = 0; i < readers; ++i) refs.signals(j, i) = std::round(rssi(rng));
      refs.positions.row(j) << j % 40, j / 40, 0;
      refs.site_index.push_back(static_cast<std::uint32_t>(j));
    }
    for (const auto screening : kScreenings)
      for (int tags : {1, 5, 64, 333, 1000}) {
        LandmarcLocator locator(4, refs, screening);
        Eigen::MatrixXd batch(readers, tags);
        for (int t = 0; t < tags; ++t)
          for (int i = 0; i < readers; ++i) batch(i, t) = std::round(rssi(rng));
        std::vector<Location> one(static_cast<std::size_t>(tags)), many(one.size());
        locator.locate_batch(batch, one);
        locator.locate_batch(batch, many, &pool);
        for (std::size_t t = 0; t < one.size(); ++t) {
          ASSERT_EQ(many[t].count, one[t].count);
          ASSERT_EQ(many[t].neighbors, one[t].neighbors) << "readers " << readers << " tag " << t;
          ASSERT_EQ(many[t].distances, one[t].distances);
          ASSERT_EQ(many[t].position, one[t].position);
        }
      }
  }
}

TEST(WorkerPoolTest, RunsEveryIndexOnceAndRethrows) {
  WorkerPool pool(4);
  EXPECT_EQ(pool.size(), 4u);
  for (std::size_t n : {0u, 1u, 7u, 1000u}) {
    std::vector<std::atomic<int>> hits(n);
    pool.parallel_for(n, [&](std::size_t i) { hits[i].fetch_add(1); });
    for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(hits[i].load(), 1) << i;
  }
  EXPECT_THROW(pool.parallel_for(100,
                                 [](std::size_t i) {
                                   if (i == 37) throw std::runtime_error("task failed");
                                 }),
               std::runtime_error);
  std::atomic<int> after{0};
  pool.parallel_for(10, [&](std::size_t) { after.fetch_add(1); });  // still usable
  EXPECT_EQ(after.load(), 10);
}

}  // namespace
}  // namespace landmarc
