#pragma once
// What a locator needs to take a dead owner's tags over without a gap or a
// duplicate (docs/services.md, "Hot standby"). Every locator keeps its own
// estimates of the last few seconds and watches landmarc/locations with a
// subscriber's own QoS (EXCLUSIVE ownership), so it sees what subscribers
// take: the owner's estimates while the owner lives, a standby's own ones
// are dropped there exactly as at every subscriber. When the owner's writer
// goes (its participant lease ran out: kill -9, SIGSTOP), the estimates a
// subscriber never took are those after the owner's last one; after a short
// margin (every subscriber has dropped the owner by then too) they are sent
// again, oldest first. Pure: no DDS, no clock of its own, no logging.

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdint>
#include <deque>
#include <map>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "landmarc/locator_service/swap_protocol.hpp"

namespace landmarc::locator_service::failover {

using Clock = std::chrono::steady_clock;
// A writer on landmarc/locations: its GUID (the DDS publication handle).
using WriterKey = std::array<std::uint8_t, 16>;

template <class Estimate>
class Ledger {
 public:
  struct Kept {
    std::string tag;
    std::uint64_t stamp_ns;
    swap::SampleId sample;
    Estimate estimate;
  };
  struct Config {
    Clock::duration keep = std::chrono::seconds(3);           // own estimates kept this long
    Clock::duration margin = std::chrono::milliseconds(250);  // after the owner is dropped
    // At most this many estimates kept (and as many seen): a fast stream of
    // many tags keeps fewer seconds, never unbounded memory.
    std::size_t max_kept = std::size_t{1} << 18;
  };

  Ledger() = default;
  explicit Ledger(Config config) : config_(config) {}

  // One of our own estimates, as written.
  void kept(std::string tag, std::uint64_t stamp_ns, swap::SampleId sample, Estimate estimate,
            Clock::time_point now) {
    kept_.push_back({{std::move(tag), stamp_ns, sample, std::move(estimate)}, now});
    prune(now);
  }

  // An estimate that the subscriber-like reader took, from `writer`.
  void observed(const std::string& tag, std::uint64_t stamp_ns, const WriterKey& writer,
                Clock::time_point now) {
    auto& n = newest_[tag];
    if (stamp_ns >= n.stamp_ns) n = {stamp_ns, writer};
    seen_.insert({tag, stamp_ns});
    seen_order_.push_back({now, {tag, stamp_ns}});
    prune(now);
  }

  // `writer` is gone (unmatched): every tag whose newest estimate came from
  // it is ours to continue, from the estimate after that one, once the
  // margin has passed. A writer we never saw is nobody's owner.
  void writer_lost(const WriterKey& writer, Clock::time_point now) {
    for (const auto& [tag, n] : newest_)
      if (n.writer == writer) gaps_.push_back({tag, n.stamp_ns, now + config_.margin});
  }

  bool has_gaps() const { return !gaps_.empty(); }

  // The kept estimates no subscriber has, for gaps whose margin is over,
  // oldest first per tag; those gaps are closed.
  std::vector<Kept> due(Clock::time_point now) {
    std::vector<Kept> out;
    std::map<std::string, std::uint64_t> after;  // tag -> the dead owner's newest stamp
    std::erase_if(gaps_, [&](const Gap& g) {
      if (g.due > now) return false;
      after[g.tag] = g.after_ns;
      return true;
    });
    if (after.empty()) return out;
    for (const auto& k : kept_) {
      const auto it = after.find(k.tag);
      if (it == after.end() || k.stamp_ns <= it->second || seen_.count({k.tag, k.stamp_ns}))
        continue;
      out.push_back(k);
    }
    std::stable_sort(out.begin(), out.end(),
                     [](const Kept& a, const Kept& b) { return a.stamp_ns < b.stamp_ns; });
    // One estimate per (tag, stamp): the first kept.
    std::set<std::pair<std::string, std::uint64_t>> once;
    std::erase_if(out, [&](const Kept& k) { return !once.insert({k.tag, k.stamp_ns}).second; });
    return out;
  }

  std::size_t kept_count() const { return kept_.size(); }

 private:
  struct Newest {
    std::uint64_t stamp_ns = 0;
    WriterKey writer{};
  };
  struct Gap {
    std::string tag;
    std::uint64_t after_ns;
    Clock::time_point due;
  };
  struct Entry : Kept {
    Clock::time_point at;
  };

  void prune(Clock::time_point now) {
    while (!kept_.empty() &&
           (now - kept_.front().at > config_.keep || kept_.size() > config_.max_kept))
      kept_.pop_front();
    while (!seen_order_.empty() && (now - seen_order_.front().first > config_.keep ||
                                    seen_order_.size() > config_.max_kept)) {
      seen_.erase(seen_order_.front().second);
      seen_order_.pop_front();
    }
  }

  Config config_;
  std::deque<Entry> kept_;
  std::map<std::string, Newest> newest_;
  std::set<std::pair<std::string, std::uint64_t>> seen_;
  std::deque<std::pair<Clock::time_point, std::pair<std::string, std::uint64_t>>> seen_order_;
  std::vector<Gap> gaps_;
};

}  // namespace landmarc::locator_service::failover
