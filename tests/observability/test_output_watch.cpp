#include <gtest/gtest.h>

#include "landmarc/observability/output_watch.hpp"

namespace landmarc::obs {
namespace {

constexpr std::int64_t kSecond = 1'000'000'000;

TEST(OutputWatch, HealthyWhileOutputGrowsStalledWhenItStops) {
  OutputWatch watch("estimates out", 30, 0);
  EXPECT_FALSE(watch.check(0, 29 * kSecond));  // nothing yet, but within the timeout
  EXPECT_FALSE(watch.check(5, 31 * kSecond));  // grew: the clock restarts at 31 s
  EXPECT_FALSE(watch.check(5, 61 * kSecond));
  const auto stalled = watch.check(5, 62 * kSecond);
  ASSERT_TRUE(stalled);
  EXPECT_NE(stalled->find("no new estimates out for 31 s"), std::string::npos) << *stalled;
  EXPECT_NE(stalled->find("5 so far"), std::string::npos) << *stalled;
  EXPECT_FALSE(watch.check(6, 63 * kSecond));  // producing again: healthy again
}

TEST(OutputWatch, NeverProducedIsAStallToo) {
  OutputWatch watch("detections out", 10, 100 * kSecond);
  EXPECT_FALSE(watch.check(0, 110 * kSecond));
  EXPECT_TRUE(watch.check(0, 111 * kSecond));
}

TEST(OutputWatch, ZeroTimeoutNeverStalls) {
  OutputWatch watch("estimates out", 0, 0);
  EXPECT_FALSE(watch.check(0, 1'000'000 * kSecond));
}

}  // namespace
}  // namespace landmarc::obs
