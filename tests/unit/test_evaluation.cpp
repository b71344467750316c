// Error figures of CONTRACT section 6 and the CDF plot.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

#include "landmarc/cdf_plot.hpp"
#include "landmarc/evaluation.hpp"

namespace landmarc {
namespace {

TEST(Evaluation, PercentilesInterpolateLikeNumpy) {
  // numpy.percentile([1, 2, 3, 4], [50, 90]) == [2.5, 3.7]
  EXPECT_DOUBLE_EQ(percentile({4, 1, 3, 2}, 0.5), 2.5);
  EXPECT_NEAR(percentile({4, 1, 3, 2}, 0.9), 3.7, 1e-12);
  EXPECT_DOUBLE_EQ(percentile({7}, 0.9), 7);
  auto s = summarize({1, 2, 3, 10});
  EXPECT_EQ(s.count, 4u);
  EXPECT_DOUBLE_EQ(s.mean_m, 4);
  EXPECT_DOUBLE_EQ(s.p50_m, 2.5);
  EXPECT_NEAR(s.p90_m, 3 + 0.7 * 7, 1e-12);
  EXPECT_DOUBLE_EQ(s.max_m, 10);
  EXPECT_EQ(summarize({}).count, 0u);
}

// Selection gives exactly the values interpolation between sorted
// neighbours gives: every size up to 40 and a large one, with repeats.
TEST(Evaluation, PercentilesEqualTheSortedComputationBitForBit) {
  std::mt19937_64 rng(3);
  std::uniform_int_distribution<int> coarse(0, 9);
  std::uniform_real_distribution<double> fine(0, 30);
  auto sorted_percentile = [](std::vector<double> v, double q) {
    std::sort(v.begin(), v.end());
    const double pos = q * static_cast<double>(v.size() - 1);
    const auto lo = static_cast<std::size_t>(std::floor(pos));
    const auto hi = std::min(lo + 1, v.size() - 1);
    return v[lo] + (v[hi] - v[lo]) * (pos - static_cast<double>(lo));
  };
  std::vector<std::size_t> sizes;
  for (std::size_t n = 1; n <= 40; ++n) sizes.push_back(n);
  sizes.push_back(100'003);
  for (const std::size_t n : sizes)
    for (const bool repeats : {true, false}) {
      std::vector<double> v(n);
      for (auto& x : v) x = repeats ? coarse(rng) : fine(rng);
      for (const double q : {0.0, 0.1, 0.5, 0.9, 0.95, 1.0})
        ASSERT_EQ(percentile(v, q), sorted_percentile(v, q)) << "n " << n << " q " << q;
      const auto s = summarize(v);
      ASSERT_EQ(s.p50_m, sorted_percentile(v, 0.5)) << "n " << n;
      ASSERT_EQ(s.p90_m, sorted_percentile(v, 0.9)) << "n " << n;
      ASSERT_EQ(s.max_m, *std::max_element(v.begin(), v.end()));
    }
}

// The rolling summary equals summarize() of the same latest errors after
// every one, through the ring's wrap, with repeats and a zero.
TEST(Evaluation, RecentErrorsSummarizeLikeTheListOfTheLatest) {
  std::mt19937_64 rng(5);
  std::uniform_int_distribution<int> coarse(0, 6);
  std::uniform_real_distribution<double> fine(0, 12);
  for (const std::size_t capacity : {1, 2, 7, 400})
    for (const bool repeats : {true, false}) {
      RecentErrors recent(capacity);
      std::vector<double> all;
      for (int i = 0; i < 1500; ++i) {
        const double e = repeats ? coarse(rng) : fine(rng);
        recent.add(e);
        all.push_back(e);
        // The ring in slot order, as the monitor's list was kept.
        std::vector<double> latest;
        const std::size_t n = std::min(all.size(), capacity);
        latest.resize(n);
        for (std::size_t j = all.size() - n; j < all.size(); ++j) latest[j % capacity] = all[j];
        const auto want = summarize(latest), got = recent.stats();
        ASSERT_EQ(got.count, want.count) << i;
        ASSERT_EQ(got.mean_m, want.mean_m) << "capacity " << capacity << " after " << i;
        ASSERT_EQ(got.p50_m, want.p50_m) << "capacity " << capacity << " after " << i;
        ASSERT_EQ(got.p90_m, want.p90_m) << "capacity " << capacity << " after " << i;
        ASSERT_EQ(got.max_m, want.max_m) << "capacity " << capacity << " after " << i;
      }
    }
  RecentErrors recent(3);
  recent.add(NAN);
  recent.add(INFINITY);
  EXPECT_EQ(recent.size(), 0u);
  EXPECT_EQ(recent.stats().count, 0u);
}

TruthFile moving_tag() {
  TruthFile t;
  t.by_tag["T"] = {{5, Vec3(0, 0, 0)}, {6, Vec3(2, 0, 0)}, {25, Vec3(10, 0, 0)}};
  return t;
}

TEST(Evaluation, TruthOfAWindowIsTheMeanOfItsRows) {
  auto t = moving_tag();
  EXPECT_EQ(*truth_for(t, "T", 0, 10.0), Vec3(1, 0, 0));
}

TEST(Evaluation, TruthFallsBackToLatestRowBeforeWindowEnd) {
  auto t = moving_tag();
  EXPECT_EQ(*truth_for(t, "T", 10, 10.0), Vec3(2, 0, 0));   // [10,20): none, latest before 20
  EXPECT_EQ(*truth_for(t, "T", 30, 10.0), Vec3(10, 0, 0));  // after the last row
}

TEST(Evaluation, TruthFallsBackToFirstRow) {
  auto t = moving_tag();
  EXPECT_EQ(*truth_for(t, "T", -100, 10.0), Vec3(0, 0, 0));
}

TEST(Evaluation, WithoutWindowTruthIsMeanOfAllRows) {
  auto t = moving_tag();
  EXPECT_EQ(*truth_for(t, "T", 0, std::nullopt), Vec3(4, 0, 0));
  EXPECT_FALSE(truth_for(t, "unknown", 0, std::nullopt));
}

TEST(Evaluation, ErrorsAre3DDistancesAndTagsWithoutTruthAreCounted) {
  TruthFile t;
  t.by_tag["T"] = {{0, Vec3(0, 0, 0)}};
  std::vector<Estimate> e = {{0, "T", Vec3(1, 2, 2), {}}, {0, "X", Vec3(0, 0, 0), {}}};
  auto errors = estimate_errors(e, t, std::nullopt);
  ASSERT_EQ(errors.errors.size(), 1u);
  EXPECT_DOUBLE_EQ(errors.errors[0], 3.0);
  EXPECT_EQ(errors.without_truth, 1u);
}

TEST(CdfPlot, OneLinePerSeriesWithLabelsAndAxes) {
  std::string svg = render_cdf_svg("Fig <5>", {{"k = 1", {0.5, 1.0, 2.0}}, {"k = 4", {0.7, 0.9}}});
  EXPECT_EQ(svg.rfind("<svg", 0), 0u);
  EXPECT_NE(svg.find("</svg>"), std::string::npos);
  auto count = [&](const std::string& needle) {
    std::size_t n = 0;
    for (auto p = svg.find(needle); p != std::string::npos; p = svg.find(needle, p + 1)) ++n;
    return n;
  };
  EXPECT_EQ(count("<polyline"), 2u);
  EXPECT_NE(svg.find("k = 4 (n=2)"), std::string::npos);
  EXPECT_NE(svg.find("Fig &lt;5&gt;"), std::string::npos);  // escaped
  EXPECT_NE(svg.find("Error distance (m)"), std::string::npos);
  EXPECT_NE(svg.find("100%"), std::string::npos);
}

}  // namespace
}  // namespace landmarc
