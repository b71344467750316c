#pragma once
// Signals samples a locator has already used, by (aggregator run, sequence
// number). Two aggregators of one run (hot standby) publish identical
// samples under identical numbers, and one that takes over sends the last
// windows again; a sample seen before is dropped, whichever sent it.

#include <cstddef>
#include <cstdint>
#include <set>
#include <utility>

namespace landmarc::locator_service {

class SeenSamples {
 public:
  static constexpr std::size_t kRemembered = 8192;

  // True the first time (run, sequence) is offered. Older than everything
  // remembered once the memory is full counts as seen.
  bool first_time(std::uint64_t run, std::uint64_t sequence) {
    const std::pair<std::uint64_t, std::uint64_t> key{run, sequence};
    if (seen_.size() >= kRemembered && key < *seen_.begin()) return false;
    if (!seen_.insert(key).second) return false;
    if (seen_.size() > kRemembered) seen_.erase(seen_.begin());
    return true;
  }

 private:
  std::set<std::pair<std::uint64_t, std::uint64_t>> seen_;
};

}  // namespace landmarc::locator_service
