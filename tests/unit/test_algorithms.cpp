// The algorithm seam: registry, exact LANDMARC behind it, virtual references,
// the tracking filter, and causality of the recommended algorithm.
#include <gtest/gtest.h>

#include <fmt/format.h>

#include <cstring>
#include <fstream>
#include <random>

#include "landmarc/algorithms/offline_locate.hpp"
#include "landmarc/algorithms/tracking_filter.hpp"
#include "landmarc/algorithms/transmit_offset.hpp"
#include "landmarc/algorithms/virtual_references.hpp"
#include "landmarc/offline.hpp"
#include "landmarc/simulator.hpp"
#include "landmarc/worker_pool.hpp"
#include "run_process.hpp"
#include "temp_dir.hpp"

namespace landmarc::algorithms {
namespace {

// A 5 x 5 grid of references 1 m apart and three readers outside it whose
// signal falls with the log of the distance: LANDMARC's weighted mean is
// biased between references, the interpolated map much less.
Site linear_grid_site() {
  Site site;
  site.name = "linear";
  site.readers = {{"A", std::nullopt}, {"B", std::nullopt}, {"C", std::nullopt}};
  for (int y = 0; y < 5; ++y)
    for (int x = 0; x < 5; ++x)
      site.reference_tags.push_back({fmt::format("R{}", y * 5 + x), Vec3(x, y, 0), {}, 0});
  site.index();
  return site;
}

Eigen::VectorXd linear_signal(const Vec3& p) {
  Eigen::VectorXd s(3);
  const Vec3 readers[3] = {{-1, -1, 0}, {5, -1, 0}, {2, 5, 0}};
  for (int i = 0; i < 3; ++i) s[i] = -40 - 25 * std::log10((p - readers[i]).norm());
  return s;
}

ReferenceSet references_of(const Site& site) {
  ReferenceSet refs;
  const auto m = static_cast<Eigen::Index>(site.reference_tags.size());
  refs.signals.resize(m, 3);
  refs.positions.resize(m, 3);
  for (Eigen::Index i = 0; i < m; ++i) {
    const Vec3 p = *site.reference_tags[static_cast<std::size_t>(i)].position;
    refs.signals.row(i) = linear_signal(p).transpose();
    refs.positions.row(i) = p.transpose();
    refs.site_index.push_back(static_cast<std::uint32_t>(i));
  }
  return refs;
}

TEST(AlgorithmRegistry, KnowsLandmarcAndResolvesTheRecommendedAlias) {
  Site site = linear_grid_site();
  EXPECT_EQ(make_locator("landmarc", {4, &site})->name(), "landmarc");
  EXPECT_EQ(make_locator("recommended", {4, &site})->name(), "posterior-offset-kalman");
  EXPECT_NE(algorithm_names().find("vire"), std::string::npos);
  EXPECT_EQ(find_algorithm("no-such"), nullptr);
  try {
    make_locator("no-such", {4, &site});
    FAIL() << "an unknown name must throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("landmarc"), std::string::npos) << e.what();
  }
}

TEST(AlgorithmRegistry, LandmarcBehindTheSeamIsLandmarcLocatorBitForBit) {
  Site site = linear_grid_site();
  auto refs = references_of(site);
  std::mt19937 rng(7);
  std::normal_distribution<double> noise(0, 3);
  // More tags than the seam locates at a time (4096), the last block short.
  constexpr std::size_t kTags = 9000;
  Eigen::MatrixXd s(3, static_cast<Eigen::Index>(kTags));
  for (Eigen::Index c = 0; c < s.cols(); ++c)
    for (Eigen::Index i = 0; i < 3; ++i)
      s(i, c) = linear_signal(Vec3(0.08 * (c % 50), 4 - 0.07 * (c % 50), 0))[i] + noise(rng);
  LandmarcLocator direct(4, refs);
  std::vector<Location> want(kTags);
  direct.locate_batch(s, want);
  WorkerPool pool(3);
  for (WorkerPool* p : {static_cast<WorkerPool*>(nullptr), &pool}) {
    SCOPED_TRACE(p ? "pool" : "one thread");
    auto locator = make_locator("landmarc", {4, &site, p});
    auto calibration = locator->calibrate(refs);
    std::vector<Fix> got(kTags);
    std::vector<TagTime> tags(kTags, TagTime{"T", 0});
    locator->locate(*calibration, s, tags, got);
    for (std::size_t i = 0; i < want.size(); ++i) {
      ASSERT_EQ(got[i].location.position, want[i].position) << i;
      ASSERT_EQ(got[i].location.count, want[i].count);
      ASSERT_EQ(got[i].location.neighbors, want[i].neighbors);
      ASSERT_EQ(got[i].location.distances, want[i].distances);
      EXPECT_TRUE(std::isnan(got[i].error_m));
    }
  }
}

TEST(VirtualReferences, LocateOffGridPointsOnANoiseFreeFieldBetterThanLandmarc) {
  Site site = linear_grid_site();
  auto refs = references_of(site);
  VirtualReferenceCalibration vire(refs, site, 4);
  EXPECT_GT(vire.choice().subdivision, 1);  // leave-one-out sees that virtual tags help
  EXPECT_GT(vire.virtual_count(), 0u);
  LandmarcLocator exact(4, refs);
  double vire_sum = 0, exact_sum = 0;
  for (double x = 0.3; x < 4; x += 0.45)
    for (double y = 0.2; y < 4; y += 0.55) {
      const Vec3 truth(x, y, 0);
      const Eigen::VectorXd s = linear_signal(truth);
      std::vector<Fix> fix(1);
      vire.locate_batch(s, fix);
      vire_sum += (fix[0].location.position - truth).norm();
      exact_sum += (exact.locate(s).position - truth).norm();
      EXPECT_TRUE(std::isfinite(fix[0].error_m));
    }
  EXPECT_LT(vire_sum, 0.8 * exact_sum)
      << "step 1/" << vire.choice().subdivision << ", " << vire.choice().neighbors
      << " neighbours, power " << vire.choice().weight_power;
}

// What a service budgets its kept calibrations by: at least the signal
// matrix (and, for virtual references, the virtual rows), not a guess.
TEST(CalibrationMemory, CountsTheSignalsAndTheVirtualRows) {
  Site site = linear_grid_site();
  auto refs = references_of(site);
  const std::size_t signal_bytes = sizeof(double) * static_cast<std::size_t>(refs.signals.size());
  const auto exact = make_locator("landmarc", {4, &site})->calibrate(refs);
  EXPECT_GE(exact->memory_bytes(), refs.memory_bytes());
  EXPECT_EQ(refs.memory_bytes(), signal_bytes + sizeof(double) * 3 * refs.size() +
                                     sizeof(std::uint32_t) * refs.site_index.capacity());
  VirtualReferenceCalibration vire(refs, site, 4);
  ASSERT_GT(vire.virtual_count(), 0u);
  EXPECT_GE(vire.memory_bytes(),
            refs.memory_bytes() + sizeof(double) * 3 * (vire.virtual_count() + refs.size()));
  EXPECT_GT(vire.memory_bytes(), exact->memory_bytes());
}

TEST(VirtualReferences, ReadersTheTagWasNotHeardByDoNotCountWhenLeaveOneOutSaysSo) {
  Site site = linear_grid_site();
  site.missing_value = -110;
  auto refs = references_of(site);
  VirtualReferenceCalibration vire(refs, site, 4);
  const Vec3 truth(2.2, 1.6, 0);
  Eigen::VectorXd s = linear_signal(truth);
  s[2] = 200;  // outside the physical range: dropped like an unheard reader
  std::vector<Fix> fix(1);
  vire.locate_batch(s, fix);
  if (vire.choice().skip_unheard) {
    EXPECT_LT((fix[0].location.position - truth).norm(), 0.6);
  }
  EXPECT_TRUE(std::isfinite(fix[0].location.position.x()));
}

// The published error radius is calibrated on the held-out references only,
// yet fresh tags as noisy as the references fall inside it for about 70 %
// of fixes (the target band is 60-80 %; a few dozen references leave some
// slack either way).
TEST(VirtualReferences, ErrorEstimateCoversAboutSeventyPercentOfNoisyTags) {
  Site site;
  site.name = "noisy";
  site.readers = {{"A", std::nullopt}, {"B", std::nullopt}, {"C", std::nullopt}};
  for (int y = 0; y < 7; ++y)
    for (int x = 0; x < 7; ++x)
      site.reference_tags.push_back(
          {fmt::format("R{}", y * 7 + x), Vec3(0.7 * x, 0.7 * y, 0), {}, 0});
  site.index();
  std::mt19937 rng(11);
  std::normal_distribution<double> noise(0, 3);
  auto noisy = [&](const Vec3& p) {
    Eigen::VectorXd s = linear_signal(p);
    for (Eigen::Index i = 0; i < s.size(); ++i) s[i] += noise(rng);
    return s;
  };
  ReferenceSet refs = references_of(site);
  for (Eigen::Index r = 0; r < refs.signals.rows(); ++r)
    refs.signals.row(r) = noisy(refs.positions.row(r).transpose()).transpose();
  VirtualReferenceCalibration vire(refs, site, 4);
  std::uniform_real_distribution<double> at(0, 4.2);
  int inside = 0;
  const int tags = 400;
  for (int t = 0; t < tags; ++t) {
    const Vec3 truth(at(rng), at(rng), 0);
    std::vector<Fix> fix(1);
    vire.locate_batch(noisy(truth), fix);
    ASSERT_TRUE(std::isfinite(fix[0].error_m));
    inside += (fix[0].location.position - truth).norm() <= fix[0].error_m;
  }
  const double covered = static_cast<double>(inside) / tags;
  EXPECT_GT(covered, 0.55);
  EXPECT_LT(covered, 0.9);
}

// On a large site the coarse search scans only the references of a tag's
// strongest readers, as many as leave-one-out says, and still finds it.
TEST(VirtualReferences, LargeSitesPruneTheCoarseSearchByStrongestReader) {
  Site site;
  site.name = "large";
  std::vector<Vec3> readers;
  for (int ry = 0; ry < 4; ++ry)
    for (int rx = 0; rx < 4; ++rx) {
      site.readers.push_back({fmt::format("A{}", ry * 4 + rx), std::nullopt});
      readers.emplace_back(6 + 12.0 * rx, 6 + 12.0 * ry, 3);
    }
  ReferenceSet refs;
  const int side = 48;  // 2,304 references 1 m apart
  refs.signals.resize(side * side, 16);
  refs.positions.resize(side * side, 3);
  auto signal = [&](const Vec3& p) {
    Eigen::VectorXd v(16);
    for (int i = 0; i < 16; ++i) v[i] = -40 - 30 * std::log10((p - readers[i]).norm());
    return v;
  };
  for (int y = 0; y < side; ++y)
    for (int x = 0; x < side; ++x) {
      const int r = y * side + x;
      site.reference_tags.push_back({fmt::format("R{}", r), Vec3(x, y, 0), {}, 0});
      refs.signals.row(r) = signal(Vec3(x, y, 0)).transpose();
      refs.positions.row(r) = Vec3(x, y, 0).transpose();
      refs.site_index.push_back(static_cast<std::uint32_t>(r));
    }
  site.index();
  VirtualReferenceCalibration vire(refs, site, 4);
  EXPECT_GT(vire.prune_readers(), 0);
  EXPECT_LE(vire.prune_readers(), 4);
  for (const Vec3& truth : {Vec3(3.3, 40.6, 0), Vec3(24.5, 24.5, 0), Vec3(45.2, 2.7, 0)}) {
    std::vector<Fix> fix(1);
    vire.locate_batch(signal(truth), fix);
    EXPECT_LT((fix[0].location.position - truth).norm(), 0.6) << truth.transpose();
  }
  // The pruned search spread over a pool: one thread's bits.
  WorkerPool pool(2);
  VirtualReferenceCalibration pooled(refs, site, 4, &pool);
  ASSERT_EQ(pooled.prune_readers(), vire.prune_readers());
  Eigen::MatrixXd batch(16, 200);
  for (Eigen::Index c = 0; c < batch.cols(); ++c)
    batch.col(c) =
        signal(Vec3(0.23 * static_cast<double>(c), 47 - 0.2 * static_cast<double>(c), 0));
  std::vector<Fix> one(200), two(200);
  vire.locate_batch(batch, one);
  pooled.locate_batch(batch, two);
  for (std::size_t c = 0; c < one.size(); ++c) {
    EXPECT_EQ(one[c].location.position, two[c].location.position) << c;
    EXPECT_EQ(std::memcmp(&one[c].error_m, &two[c].error_m, sizeof(double)), 0) << c;
  }
}

TEST(TrackingFilter, StillTagSpreadShrinksAndAWalkIsFollowed) {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0, 0.7);
  TrackingParameters params;
  TagTrack still, walker;
  double raw_spread = 0, filtered_spread = 0, walk_raw = 0, walk_filtered = 0;
  const int n = 400;
  for (int i = 0; i < n; ++i) {
    const double t = 2.0 * i;
    Fix f;
    f.location.count = 4;
    f.error_m = 0.7 * 1.5518;
    f.location.position = Vec3(2 + noise(rng), 2 + noise(rng), 0);
    const Fix out = still.update(t, f, params);
    if (i >= 20) {
      raw_spread += (f.location.position - Vec3(2, 2, 0)).norm();
      filtered_spread += (out.location.position - Vec3(2, 2, 0)).norm();
    }
    const Vec3 truth(0.4 * t, 1, 0);
    f.location.position = truth + Vec3(noise(rng), noise(rng), 0);
    const Fix w = walker.update(t, f, params);
    if (i >= 20) {
      walk_raw += (f.location.position - truth).norm();
      walk_filtered += (w.location.position - truth).norm();
    }
  }
  EXPECT_LT(filtered_spread, 0.5 * raw_spread);
  EXPECT_LT(walk_filtered, walk_raw);
}

// A fix no model explains is not used; a jump (the same far fix again) is
// followed within three fixes, by the bank's fastest model or a restart.
TEST(TrackingFilter, AnOutlierFixIsGatedAndAJumpIsFollowed) {
  TrackingParameters params;
  TagTrack track;
  Fix f;
  f.location.count = 4;
  f.error_m = 0.5;
  for (int i = 0; i < 30; ++i) {
    f.location.position = Vec3(1, 1, 0);
    track.update(i, f, params);
  }
  f.location.position = Vec3(9, 9, 0);
  const Fix gated = track.update(30, f, params);
  EXPECT_LT((gated.location.position - Vec3(1, 1, 0)).norm(), 0.1);
  track.update(31, f, params);
  const Fix followed = track.update(32, f, params);
  EXPECT_LT((followed.location.position - Vec3(9, 9, 0)).norm(), 0.2);
  // A far jump, beyond what any model's acceleration reaches in a second:
  // gated three times, then the track restarts exactly there.
  f.location.position = Vec3(90, 90, 0);
  for (int i = 33; i < 35; ++i) {
    const Fix held = track.update(i, f, params);
    EXPECT_GT((held.location.position - Vec3(90, 90, 0)).norm(), 50.0) << i;
  }
  const Fix restarted = track.update(35, f, params);
  EXPECT_LT((restarted.location.position - Vec3(90, 90, 0)).norm(), 1e-9);
}

// Fixes scattered around one spot are not taken for motion; a walk is, once
// the test has its fixes.
TEST(TrackingFilter, MotionTestTellsAWalkerFromAStillTag) {
  std::mt19937 rng(5);
  std::normal_distribution<double> noise(0, 0.7);
  TrackingParameters params;
  TagTrack still, walker;
  int still_moving = 0, walker_moving = 0, judged = 0;
  for (int i = 0; i < 300; ++i) {
    const double t = 2.0 * i;
    Fix f;
    f.location.count = 4;
    f.error_m = 0.7 * 1.5518;
    f.location.position = Vec3(2 + noise(rng), 2 + noise(rng), 0);
    still.update(t, f, params);
    // Back and forth along 12 m at 0.5 m/s.
    const double along = std::fmod(0.5 * t, 24.0);
    f.location.position =
        Vec3(along < 12 ? along : 24 - along, 1, 0) + Vec3(noise(rng), noise(rng), 0);
    walker.update(t, f, params);
    if (i < TagTrack::kMotionFixes) continue;
    ++judged;
    still_moving += still.moving();
    walker_moving += walker.moving();
  }
  EXPECT_LT(still_moving, judged / 50);
  EXPECT_GT(walker_moving, judged * 8 / 10);  // the turns look like a pause
}

// A tag that transmits 8 dB stronger than the references reads as nearer to
// every reader: its offset is learned over its windows and taken off, while
// its first window is the inner algorithm's answer bit for bit.
TEST(TransmitOffset, ALearnedOffsetIsTakenOffAndTheFirstWindowIsUnchanged) {
  Site site = linear_grid_site();
  auto refs = references_of(site);
  auto plain = make_locator("vire", {4, &site});
  auto offset = make_locator("vire-offset", {4, &site});
  EXPECT_EQ(offset->name(), "vire-offset");
  const auto plain_cal = plain->calibrate(refs);
  const auto offset_cal = offset->calibrate(refs);
  std::mt19937 rng(9);
  std::normal_distribution<double> noise(0, 0.5);
  double plain_error = 0, offset_error = 0;
  const int windows = 60;
  for (int w = 0; w < windows; ++w) {
    // A walk around the grid's middle, so the map's bias averages out.
    const double a = 0.3 * w;
    const Vec3 truth(2 + 1.2 * std::cos(a), 2 + 1.2 * std::sin(a), 0);
    Eigen::MatrixXd s(3, 1);
    s.col(0) = linear_signal(truth);
    for (Eigen::Index i = 0; i < 3; ++i) s(i, 0) += 8 + noise(rng);
    const TagTime tag{"T", 2.0 * w};
    std::vector<Fix> p(1), o(1);
    plain->locate(*plain_cal, s, std::span(&tag, 1), p);
    offset->locate(*offset_cal, s, std::span(&tag, 1), o);
    if (w == 0) {
      EXPECT_EQ(p[0].location.position, o[0].location.position);
      EXPECT_TRUE(std::isfinite(o[0].signal_residual));
      EXPECT_GT(o[0].signal_residual, 0);  // stronger than the map says
    }
    if (w >= windows / 2) {
      plain_error += (p[0].location.position - truth).norm();
      offset_error += (o[0].location.position - truth).norm();
    }
  }
  EXPECT_LT(offset_error, 0.5 * plain_error);
}

// Cutting the readings leaves every earlier window's estimate unchanged, bit
// for bit: the recommended algorithm uses nothing from later windows.
TEST(Recommended, EstimatesOfEarlierWindowsDoNotDependOnLaterReadings) {
  Site site = load_site(std::string(LANDMARC_SITES_DIR) + "/paper-walk-rssi.json");
  TagTable tags(site);
  Simulator sim(site, 11);
  std::vector<Reading> readings;
  sim.advance(120.0, readings);
  const double cut = 70.0, window = 2.0;
  std::vector<Reading> head;
  for (const auto& r : readings)
    if (r.time_s < cut) head.push_back(r);
  auto full_locator = make_locator("recommended", {site.k, &site});
  auto head_locator = make_locator("recommended", {site.k, &site});
  const auto full =
      locate_windows(window_signals(readings, site.reader_count(), site.missing_value, window),
                     site, tags, *full_locator);
  const auto part =
      locate_windows(window_signals(head, site.reader_count(), site.missing_value, window), site,
                     tags, *head_locator);
  std::size_t compared = 0;
  for (std::size_t i = 0; i < part.estimates.size(); ++i) {
    if (part.estimates[i].window_start_s + window > cut) break;  // the cut window itself
    ASSERT_LT(i, full.estimates.size());
    EXPECT_EQ(part.estimates[i].tag_id, full.estimates[i].tag_id);
    EXPECT_EQ(part.estimates[i].position, full.estimates[i].position) << i;
    EXPECT_EQ(part.error_m[i], full.error_m[i]) << i;
    ++compared;
  }
  EXPECT_GT(compared, 100u);
}

// evaluate --algorithm a,b: one row and one CDF curve per algorithm; an
// unknown name or site algorithm is a usage error naming the known ones.
TEST(AlgorithmCli, EvaluateComparesSeveralAlgorithmsAndRejectsUnknownOnes) {
  testing::TempDir dir;
  const std::string site_dir = std::string(LANDMARC_DATASETS_DIR) + "/spachos/scenario1-ble";
  const auto svg = dir.path() / "cdf.svg";
  auto r = testing::run_process(
      {LANDMARC_CLI_PATH, "evaluate", "--site", site_dir + "/site.json", "--readings",
       site_dir + "/readings.csv", "--truth", site_dir + "/truth.csv", "--algorithm",
       "landmarc,vire,recommended", "--cdf", svg.string()},
      dir.path().string());
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(std::count(r.out.begin(), r.out.end(), '\n'), 4) << r.out;  // header + 3 rows
  for (const char* name : {"landmarc ", "vire ", "recommended "})
    EXPECT_NE(r.out.find(name), std::string::npos) << name << " in " << r.out;
  std::ifstream in(svg);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  std::size_t curves = 0;
  for (auto p = text.find("<polyline"); p != std::string::npos; p = text.find("<polyline", p + 1))
    ++curves;
  EXPECT_EQ(curves, 3u);

  auto bad = testing::run_process({LANDMARC_CLI_PATH, "evaluate", "--site", site_dir + "/site.json",
                                   "--readings", site_dir + "/readings.csv", "--truth",
                                   site_dir + "/truth.csv", "--algorithm", "landmarc,nope"},
                                  dir.path().string());
  EXPECT_EQ(bad.exit_code, 2);
  EXPECT_NE(bad.err.find("unknown algorithm 'nope'"), std::string::npos) << bad.err;
  EXPECT_NE(bad.err.find("recommended"), std::string::npos) << bad.err;

  const auto site = dir.write("site.json", R"({"name":"x","readers":[{"id":"R1"}],
      "reference_tags":[{"id":"A","position":{"x":0,"y":0}}],
      "locator":{"algorithm":"nope"}})");
  auto bad_site =
      testing::run_process({LANDMARC_CLI_PATH, "locate", "--site", site.string(), "--readings",
                            site_dir + "/readings.csv", "--out", (dir.path() / "e.csv").string()},
                           dir.path().string());
  EXPECT_EQ(bad_site.exit_code, 2);
  EXPECT_NE(bad_site.err.find("locator.algorithm"), std::string::npos) << bad_site.err;
}

}  // namespace
}  // namespace landmarc::algorithms
