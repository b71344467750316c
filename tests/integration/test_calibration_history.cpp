// The locator's calibration snapshots by (aggregator run, epoch): a
// restarted aggregator numbers its epochs from 1 again, and its windows must
// be located with its own snapshots, never with the previous run's.

#include <gtest/gtest.h>

#include "landmarc/dds/topics.hpp"
#include "landmarc/locator_service/calibration_history.hpp"

namespace landmarc::locator_service {
namespace {

using History = CalibrationHistory<int>;
using Outcome = History::Outcome;

TEST(CalibrationHistory, ANewRunsEpochsAreNotOlderThanTheDeadRunsLast) {
  History h;
  for (std::uint64_t e = 1; e <= 85; ++e) h.add(1000, e, static_cast<int>(e));
  // The new run's first window, before its snapshot arrived: wait, do not
  // take the dead run's epoch 85.
  EXPECT_EQ(h.find(2000, 1, true, false).outcome, Outcome::Wait);
  h.add(2000, 1, -1);
  const auto f = h.find(2000, 1, true, false);
  ASSERT_EQ(f.outcome, Outcome::Exact);
  EXPECT_EQ(*f.value, -1);
  // Epoch 2 of the new run not here yet: wait, even though run 1000 has one.
  EXPECT_EQ(h.find(2000, 2, true, false).outcome, Outcome::Wait);
  // The old run's windows still find their own snapshots.
  EXPECT_EQ(*h.find(1000, 40, true, false).value, 40);
}

TEST(CalibrationHistory, WithoutASnapshotOfItsRunAWindowIsDroppedNotFalsified) {
  History h;
  h.add(1000, 85, 85);
  EXPECT_EQ(h.find(2000, 3, true, true).outcome, Outcome::None);
  EXPECT_EQ(h.find(2000, 3, false, true).outcome, Outcome::None);  // sliding too
  EXPECT_EQ(h.find(2000, 3, false, false).outcome, Outcome::Wait);
}

TEST(CalibrationHistory, InexactOnlyWithinTheSameRun) {
  History h;
  h.add(7, 5, 5);
  h.add(7, 9, 9);
  h.add(8, 1, 100);
  // Epoch 6 of run 7 will never come (9 is newer): the newest of run 7.
  auto f = h.find(7, 6, true, false);
  EXPECT_EQ(f.outcome, Outcome::Newer);
  EXPECT_EQ(*f.value, 9);
  EXPECT_EQ(f.epoch, 9u);
  // Waiting is over for epoch 12 of run 7: still run 7's newest, never run 8's.
  EXPECT_EQ(h.find(7, 12, true, false).outcome, Outcome::Wait);
  f = h.find(7, 12, true, true);
  EXPECT_EQ(f.outcome, Outcome::Newer);
  EXPECT_EQ(*f.value, 9);
  // Sliding: the newest of its run.
  EXPECT_EQ(*h.find(7, 0, false, false).value, 9);
  EXPECT_EQ(*h.find(8, 0, false, false).value, 100);
}

TEST(CalibrationHistory, KeepsABoundedNumberOfEpochsPerRunAndOfRuns) {
  History h;
  for (std::uint64_t e = 1; e <= 100; ++e) h.add(1, e, 0);
  EXPECT_EQ(h.find(1, 100 - History::kEpochsPerRun, true, false).outcome, Outcome::Newer);
  EXPECT_EQ(h.find(1, 100 - History::kEpochsPerRun + 1, true, false).outcome, Outcome::Exact);
  // A second run does not evict the first's epochs.
  for (std::uint64_t e = 1; e <= 100; ++e) h.add(2, e, 0);
  EXPECT_EQ(h.find(1, 100, true, false).outcome, Outcome::Exact);
  for (std::uint64_t run = 3; run <= 2 + History::kRuns; ++run) h.add(run, 1, 0);
  EXPECT_FALSE(h.has_run(1));
  EXPECT_FALSE(h.has_run(2));
  EXPECT_TRUE(h.has_run(2 + History::kRuns));
  const std::pair<std::uint64_t, std::uint64_t> newest{2 + History::kRuns, 1};
  EXPECT_EQ(h.newest(), newest);
}

TEST(CalibrationHistory, ABigSitesSnapshotsAreBoundedByBytes) {
  History h(64, 10'000);  // room for ten snapshots of 1,000 bytes
  for (std::uint64_t e = 1; e <= 30; ++e) h.add(1, e, static_cast<int>(e), 1'000);
  EXPECT_EQ(h.size(), 10u);
  EXPECT_EQ(h.bytes(), 10'000u);
  EXPECT_EQ(h.find(1, 20, true, false).outcome, Outcome::Newer);
  EXPECT_EQ(*h.find(1, 21, true, false).value, 21);
  EXPECT_EQ(*h.find(1, 30, true, false).value, 30);
  // A new run's snapshots take the old run's spare epochs first, but the
  // old run keeps its newest for the windows it still has queued.
  for (std::uint64_t e = 1; e <= 9; ++e) h.add(2, e, 100 + static_cast<int>(e), 1'000);
  EXPECT_EQ(h.size(), 10u);
  ASSERT_TRUE(h.has_run(1));
  EXPECT_EQ(h.find(1, 30, true, false).outcome, Outcome::Exact);
  EXPECT_EQ(h.find(1, 29, true, true).outcome, Outcome::Newer);
  EXPECT_EQ(*h.find(2, 1, true, false).value, 101);
  // From then on the new run's own oldest epochs go; the old run's newest
  // stays until runs are evicted by count.
  h.add(2, 10, 110, 1'000);
  EXPECT_TRUE(h.has_run(1));
  EXPECT_EQ(h.find(2, 1, true, true).outcome, Outcome::Newer);
  EXPECT_EQ(*h.find(2, 2, true, false).value, 102);
  EXPECT_EQ(h.size(), 10u);
  EXPECT_EQ(h.bytes(), 10'000u);
}

TEST(CalibrationHistory, ASnapshotLargerThanTheBudgetIsStillKeptAlone) {
  History h(64, 1'000);
  h.add(1, 1, 1, 400);
  h.add(1, 2, 2, 5'000);
  EXPECT_EQ(h.size(), 1u);
  EXPECT_EQ(*h.find(1, 2, true, false).value, 2);
  EXPECT_EQ(h.bytes(), 5'000u);
  // A hot standby's copy of a kept epoch is not counted twice.
  h.add(1, 2, 99, 5'000);
  EXPECT_EQ(h.bytes(), 5'000u);
  EXPECT_EQ(*h.find(1, 2, true, false).value, 2);
}

TEST(CalibrationHistoryDepth, SmallSitesKeepSixtyFourAndBigOnesFewerButTwo) {
  EXPECT_EQ(dds::calibration_history_depth(0), 64);
  EXPECT_EQ(dds::calibration_history_depth(16 * 4 * 8), 64);  // the paper's testbed
  const std::size_t warehouse = 10'000 * (64 * 8 + 32);       // 10,000 references, 64 readers
  const int depth = dds::calibration_history_depth(warehouse);
  EXPECT_LT(depth, 64);
  EXPECT_LE(static_cast<std::size_t>(depth) * warehouse, dds::kCalibrationHistoryBytes);
  EXPECT_GT(static_cast<std::size_t>(depth + 1) * warehouse, dds::kCalibrationHistoryBytes);
  EXPECT_EQ(dds::calibration_history_depth(dds::kCalibrationHistoryBytes), 2);
}

}  // namespace
}  // namespace landmarc::locator_service
