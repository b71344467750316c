// The paper reproduction in reduced form: fewer one-hour groups, the same
// sites, the same seed, and still the paper's k = 4 median range.
#include <gtest/gtest.h>

#include <algorithm>
#include <map>

#include "landmarc/simulator_experiments.hpp"

namespace landmarc {
namespace {

const std::filesystem::path kSites = LANDMARC_SITES_DIR;

TEST(Paper, ReducedStandardRunKeepsTheK4MedianInThePapersRange) {
  PaperOptions options{kSites, kPaperDefaultSeed, 12, {"fig5"}};
  const auto figures = run_paper_experiments(options);
  ASSERT_EQ(figures.size(), 1u);
  ASSERT_EQ(figures[0].series.size(), 5u);
  const auto& k4 = figures[0].series[3];
  EXPECT_EQ(k4.label, "k = 4");
  EXPECT_EQ(k4.stats.count, 12u * 8u);  // 12 groups x 8 tracking tags
  EXPECT_GE(k4.stats.p50_m, 0.8);
  EXPECT_LE(k4.stats.p50_m, 1.2);
  // k = 1 is clearly worse than k = 4, as in figure 5.
  EXPECT_GT(figures[0].series[0].stats.mean_m, k4.stats.mean_m);
}

TEST(Paper, AGroupIsOneHourWithOneEstimatePerTrackingTag) {
  const Site site = load_site(kSites / "paper-standard.json");
  const auto runs = simulate_and_evaluate(site, 5, 6, {4, 1});
  ASSERT_EQ(runs.size(), 2u);
  for (const auto& g : runs) {
    ASSERT_EQ(g.errors.size(), 6u * 8u);
    std::map<double, int> per_window;
    for (double t : g.window_start_s) ++per_window[t];
    ASSERT_EQ(per_window.size(), 6u);
    for (const auto& [t, n] : per_window) {
      EXPECT_EQ(std::fmod(t, 3600.0), 0.0);
      EXPECT_EQ(n, 8);
    }
    for (double e : g.errors) EXPECT_LT(e, 5.0);  // inside a 3 x 3 m grid
  }
  EXPECT_NE(runs[0].errors, runs[1].errors);  // k matters
}

TEST(Paper, DayAndNightGroupsAreSelectedByHourOfDay) {
  GroupedErrors g;
  for (int h = 0; h < 48; ++h) {
    g.errors.push_back(h);
    g.window_start_s.push_back(h * 3600.0);
  }
  EXPECT_EQ(g.between_hours(10, 15), (std::vector<double>{10, 11, 12, 13, 14, 34, 35, 36, 37, 38}));
  EXPECT_EQ(g.between_hours(0, 5), (std::vector<double>{0, 1, 2, 3, 4, 24, 25, 26, 27, 28}));
}

TEST(Paper, MissingSiteIsASiteError) {
  PaperOptions options{"/nonexistent", kPaperDefaultSeed, 1, {"fig5"}};
  EXPECT_THROW(run_paper_experiments(options), SiteError);
}

}  // namespace
}  // namespace landmarc
