#pragma once
// Event-time windows of the calibration aggregator, without DDS.
//
// Tumbling: the windows [jW, (j+1)W) of CONTRACT 5.1 with the mean per
// (tag, reader) of 5.2. A window closes once the watermark (newest event time
// seen minus the grace period) passes its end, or at end of stream; a reading
// for a window already closed is late and counted, never silently merged.
//
// Sliding: per (tag, reader), the mean of the readings in (now - W, now],
// where now is the newest event time seen; updated as readings arrive.

#include <cstdint>
#include <deque>
#include <map>
#include <unordered_map>
#include <vector>

#include "landmarc/signals.hpp"

namespace landmarc::aggregator {

class TumblingWindows {
 public:
  TumblingWindows(std::size_t reader_count, double missing_value, double window_s, double grace_s);

  // False (and counted) when the reading's window has already closed, or
  // when its time has no window number (see window_index).
  bool add(std::uint32_t tag, std::uint32_t reader, double value, double time_s);

  // Closed windows in ascending order: those the watermark has passed, or
  // all of them with `everything` (end of stream).
  std::vector<WindowSignals> close(bool everything = false);

  double watermark() const { return newest_ - grace_; }
  std::size_t open_windows() const { return open_.size(); }
  std::uint64_t late() const { return late_; }
  std::uint64_t out_of_range() const { return out_of_range_; }

 private:
  std::size_t readers_;
  double missing_;
  double window_;
  double grace_;
  // One open window's sums per (tag, reader), indexed directly by the
  // TagTable index (no hash lookup per reading); the means are those of
  // SignalAccumulator, summed in the same order, so the same bits.
  class Cells {
   public:
    void add(std::uint32_t tag, std::uint32_t reader, double value, std::size_t readers);
    WindowSignals take(std::int64_t index, double start_s, std::size_t readers, double missing);

   private:
    struct Cell {
      double sum = 0;
      std::uint32_t count = 0;
    };
    std::vector<std::uint32_t> slot_of_;  // tag -> slot + 1; 0: not in this window
    std::vector<std::uint32_t> tags_;     // tag of each slot, in arrival order
    std::vector<Cell> cells_;             // slot * readers + reader
  };
  double newest_ = -1e300;
  bool any_closed_ = false;
  std::int64_t last_closed_ = 0;
  std::map<std::int64_t, Cells> open_;
  std::vector<Cells> spare_;  // closed windows' storage, reused (capacity kept)
  std::uint64_t late_ = 0;
  std::uint64_t out_of_range_ = 0;
};

class SlidingWindows {
 public:
  SlidingWindows(std::size_t reader_count, double missing_value, double window_s);

  void add(std::uint32_t tag, std::uint32_t reader, double value, double time_s);
  double now() const { return newest_; }

  // The tag's vector over (now - W, now]; false when nothing of it is left
  // in the window. `newest_s` receives the time of its newest reading.
  bool vector(std::uint32_t tag, Eigen::Ref<Eigen::VectorXd> out, double* newest_s = nullptr);

 private:
  struct Cell {
    std::deque<std::pair<double, double>> readings;  // (time_s, value), ascending time
    double sum = 0;
  };
  std::size_t readers_;
  double missing_;
  double window_;
  double newest_ = -1e300;
  std::unordered_map<std::uint32_t, std::vector<Cell>> cells_;
};

}  // namespace landmarc::aggregator
