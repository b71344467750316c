#pragma once
// The calibration snapshots a locator keeps, keyed by (aggregator run,
// epoch): epochs count from 1 in every run of an aggregator, so an epoch
// number alone would match a new run's windows to a dead run's snapshot.
// A window is only ever located with a snapshot of its own run.
// What it keeps is bounded by count (per run, and runs) and by bytes: a
// big site's snapshots are megabytes each.

#include <algorithm>
#include <cstddef>
#include <cstdint>
#include <iterator>
#include <limits>
#include <map>
#include <set>
#include <utility>

namespace landmarc::locator_service {

template <class Value>
class CalibrationHistory {
 public:
  static constexpr std::size_t kEpochsPerRun = 64;
  static constexpr std::size_t kRuns = 4;

  explicit CalibrationHistory(std::size_t epochs_per_run = kEpochsPerRun,
                              std::size_t byte_budget = std::numeric_limits<std::size_t>::max())
      : epochs_per_run_(std::max<std::size_t>(epochs_per_run, 1)), byte_budget_(byte_budget) {}

  // The first snapshot of a (run, epoch) stays: hot-standby aggregators of
  // one run send the same one twice. `bytes`: what the value holds.
  void add(std::uint64_t incarnation, std::uint64_t epoch, Value value, std::size_t bytes = 0) {
    if (by_key_.try_emplace({incarnation, epoch}, Entry{std::move(value), bytes}).second)
      bytes_ += bytes;
    // Oldest epochs of this run first, then whole runs, oldest first.
    while (count(incarnation) > epochs_per_run_) erase(by_key_.lower_bound({incarnation, 0}));
    while (runs().size() > kRuns) {
      const auto oldest = *runs().begin();
      while (has_run(oldest)) erase(by_key_.lower_bound({oldest, 0}));
    }
    // Over the byte budget: the oldest epoch of the oldest run that has
    // more than one (every run keeps its newest, for its queued windows),
    // then the oldest runs, until one snapshot is left.
    while (bytes_ > byte_budget_ && by_key_.size() > 1) erase(oldest_spare());
  }
  bool empty() const { return by_key_.empty(); }
  std::size_t size() const { return by_key_.size(); }
  std::size_t bytes() const { return bytes_; }
  bool has_run(std::uint64_t incarnation) const { return count(incarnation) > 0; }

  enum class Outcome {
    Exact,  // the snapshot the window was computed with
    Wait,   // not here yet (its run's snapshots are older, or none of its run yet)
    Newer,  // the exact one is gone: the newest of the window's run (inexact)
    None,   // nothing of the window's run, and waiting is over
  };
  struct Found {
    Outcome outcome;
    const Value* value = nullptr;
    std::uint64_t epoch = 0;
  };

  // Tumbling windows want their exact epoch; sliding ones (`exact` false)
  // the newest of their run. `force`: waiting is over.
  Found find(std::uint64_t incarnation, std::uint64_t epoch, bool exact, bool force) const {
    const auto first = by_key_.lower_bound({incarnation, 0});
    const auto end = run_end(incarnation);
    if (first == end) return {force ? Outcome::None : Outcome::Wait};
    const auto newest = std::prev(end);
    if (!exact) return {Outcome::Exact, &newest->second.value, newest->first.second};
    if (auto it = by_key_.find({incarnation, epoch}); it != by_key_.end())
      return {Outcome::Exact, &it->second.value, epoch};
    if (!force && newest->first.second < epoch) return {Outcome::Wait};
    return {Outcome::Newer, &newest->second.value, newest->first.second};
  }

  // The newest (run, epoch), for status lines; {0, 0} when empty.
  std::pair<std::uint64_t, std::uint64_t> newest() const {
    return by_key_.empty() ? std::pair<std::uint64_t, std::uint64_t>{0, 0}
                           : by_key_.rbegin()->first;
  }

 private:
  struct Entry {
    Value value;
    std::size_t bytes = 0;
  };
  using Map = std::map<std::pair<std::uint64_t, std::uint64_t>, Entry>;
  void erase(typename Map::iterator it) {
    bytes_ -= it->second.bytes;
    by_key_.erase(it);
  }
  typename Map::iterator oldest_spare() {
    for (const auto run : runs())
      if (count(run) > 1) return by_key_.lower_bound({run, 0});
    return by_key_.begin();
  }
  typename Map::const_iterator run_end(std::uint64_t incarnation) const {
    return by_key_.upper_bound({incarnation, std::numeric_limits<std::uint64_t>::max()});
  }
  typename Map::iterator run_end(std::uint64_t incarnation) {
    return by_key_.upper_bound({incarnation, std::numeric_limits<std::uint64_t>::max()});
  }
  std::size_t count(std::uint64_t incarnation) const {
    return static_cast<std::size_t>(
        std::distance(by_key_.lower_bound({incarnation, 0}), run_end(incarnation)));
  }
  std::set<std::uint64_t> runs() const {
    std::set<std::uint64_t> r;
    for (const auto& [key, _] : by_key_) r.insert(key.first);
    return r;
  }
  std::size_t epochs_per_run_;
  std::size_t byte_budget_;
  std::size_t bytes_ = 0;
  Map by_key_;
};

}  // namespace landmarc::locator_service
