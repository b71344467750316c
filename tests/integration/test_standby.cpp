// Hot standby building blocks: numbers that depend on the window only, the
// rule that withholds windows an aggregator did not see whole, and the
// locator's memory of samples already used.

#include <gtest/gtest.h>

#include <limits>

#include "landmarc/aggregator/aggregator.hpp"
#include "landmarc/aggregator/standby.hpp"
#include "landmarc/locator_service/seen_samples.hpp"

namespace landmarc::aggregator {
namespace {

TEST(StandbyNumbers, AscendInWindowAndChunkAndNeverOverflow) {
  EXPECT_GE(window_epoch(-kMaxWindowIndex), 1u);
  EXPECT_LT(window_epoch(-1), window_epoch(0));
  EXPECT_LT(window_sequence(-kMaxWindowIndex, 0), window_sequence(-kMaxWindowIndex, 1));
  EXPECT_LT(window_sequence(7, kMaxChunksPerWindow - 1), window_sequence(8, 0));
  EXPECT_GT(window_sequence(-kMaxWindowIndex, 0), 0u);
  // The largest number still fits: no wrap-around to small numbers.
  EXPECT_GT(window_sequence(kMaxWindowIndex, kMaxChunksPerWindow - 1),
            window_sequence(kMaxWindowIndex - 1, 0));
  EXPECT_LT(window_epoch(kMaxWindowIndex),
            std::numeric_limits<std::uint64_t>::max() / kMaxChunksPerWindow);
}

TEST(StandbyNumbers, ChunksNeverExceedTheLimit) {
  EXPECT_EQ(tags_per_chunk(100, 512), 512u);
  const std::size_t tracking = 1'000'000;
  const std::size_t per = tags_per_chunk(tracking, 512);
  EXPECT_LE((tracking + per - 1) / per, kMaxChunksPerWindow);
}

TEST(WindowTrust, AnAggregatorThatSawTheStreamFromItsStartTrustsEveryWindow) {
  WindowTrust t;
  t.on_batch(false, 0);
  t.on_batch(false, 3);
  EXPECT_TRUE(t.whole(0));
  EXPECT_TRUE(t.whole(3));
}

TEST(WindowTrust, JoiningLateOrLosingBatchesWithholdsTheWindowsTheyReach) {
  WindowTrust t;
  t.on_batch(true, 5);  // first batch seen is not the stream's first
  EXPECT_FALSE(t.whole(5));
  EXPECT_TRUE(t.whole(6));
  t.on_batch(false, 9);
  t.on_batch(true, 12);  // batches went missing
  EXPECT_FALSE(t.whole(12));
  EXPECT_TRUE(t.whole(13));
}

TEST(WindowTrust, ALossWithoutReadingsWithholdsEverythingUntilReadingsSayHowFar) {
  WindowTrust t;
  t.on_batch(true, std::nullopt);
  EXPECT_FALSE(t.whole(100));
  t.on_batch(false, 4);
  EXPECT_FALSE(t.whole(4));
  EXPECT_TRUE(t.whole(5));
}

// Without --window a power-level site gets one scan cycle, as `landmarc up`
// gives it, not 60 s (a quarter of the paper's 240 s cycle).
TEST(AggregatorDefaults, PowerLevelWindowIsOneScanCycle) {
  Site site;
  site.signal = SignalKind::PowerLevel;
  EXPECT_EQ(default_window_s(site), 240.0);
  site.simulation.set_range_dwell_s(10);
  EXPECT_EQ(default_window_s(site), 80.0);
  site.signal = SignalKind::RssiDbm;
  EXPECT_EQ(default_window_s(site), 60.0);
}

}  // namespace
}  // namespace landmarc::aggregator

namespace landmarc::locator_service {
namespace {

TEST(SeenSamples, EverySampleIsUsedOnceWhicheverAggregatorSentIt) {
  SeenSamples seen;
  EXPECT_TRUE(seen.first_time(1, 10));
  EXPECT_FALSE(seen.first_time(1, 10));  // the standby's copy
  EXPECT_TRUE(seen.first_time(2, 10));   // another run
  EXPECT_TRUE(seen.first_time(1, 9));    // a window re-sent late, not seen before
  EXPECT_FALSE(seen.first_time(1, 9));
}

TEST(SeenSamples, MemoryIsBoundedAndForgetsTheOldest) {
  SeenSamples seen;
  for (std::uint64_t s = 1; s <= SeenSamples::kRemembered + 10; ++s)
    ASSERT_TRUE(seen.first_time(1, s));
  EXPECT_FALSE(seen.first_time(1, 1));  // older than anything remembered: treated as seen
  EXPECT_FALSE(seen.first_time(1, SeenSamples::kRemembered));
}

}  // namespace
}  // namespace landmarc::locator_service
