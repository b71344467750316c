#pragma once
// What lets two aggregators of one stream stand in for each other (hot
// standby, docs/services.md): in tumbling mode every number an aggregator
// puts on its output is a function of the window it belongs to, so two
// aggregators that saw the same readings publish the same samples, and a
// locator cannot tell which one it heard. And an aggregator publishes only
// windows it saw whole: after it joined a running stream, or after batches
// went missing, the windows those readings may have fallen in are withheld.

#include <algorithm>
#include <cstdint>
#include <optional>

#include "landmarc/signals.hpp"

namespace landmarc::aggregator {

// Signals samples per window at most; a larger window puts more tags in
// each sample rather than use more numbers.
inline constexpr std::uint32_t kMaxChunksPerWindow = 512;

// The calibration epoch of the table as window `window` left it: grows with
// the window, never 0 (kMaxWindowIndex bounds every window number).
inline std::uint64_t window_epoch(std::int64_t window) {
  return static_cast<std::uint64_t>(window + kMaxWindowIndex) + 1;
}

// The sequence number of chunk `chunk` of window `window`: ascending in
// (window, chunk), never 0; fits in 64 bits for every window number.
inline std::uint64_t window_sequence(std::int64_t window, std::uint32_t chunk) {
  return window_epoch(window) * kMaxChunksPerWindow + chunk;
}

// Tags per signals sample for a window with `tracking` tracking tags, so
// that it needs at most kMaxChunksPerWindow samples.
inline std::size_t tags_per_chunk(std::size_t tracking, std::size_t wanted) {
  return std::max(wanted, (tracking + kMaxChunksPerWindow - 1) / kMaxChunksPerWindow);
}

// Which windows this aggregator saw from their first reading on.
class WindowTrust {
 public:
  // One batch from a gateway: `missed` when batches before it never arrived
  // (a first batch numbered above 1 is one: the stream ran before this
  // aggregator heard it); `newest_window` the window of its newest reading.
  void on_batch(bool missed, std::optional<std::int64_t> newest_window) {
    pending_ = pending_ || missed;
    if (!pending_ || !newest_window) return;
    // Missing readings may belong to any window up to the newest one this
    // batch reaches; windows after it start after the loss.
    if (!trusted_from_ || *newest_window + 1 > *trusted_from_) trusted_from_ = *newest_window + 1;
    pending_ = false;
  }
  // Until a batch with readings says how far a loss reaches, nothing is whole.
  bool whole(std::int64_t window) const {
    return !pending_ && (!trusted_from_ || window >= *trusted_from_);
  }

 private:
  bool pending_ = false;
  std::optional<std::int64_t> trusted_from_;
};

}  // namespace landmarc::aggregator
