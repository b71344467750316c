#pragma once
// Signal vectors (CONTRACT 5.1-5.3): per window, the mean value of each tag at
// each reader, and the calibration table of reference-tag vectors carried
// forward from the latest window in which each reference tag was heard.

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <span>
#include <unordered_map>
#include <vector>

#include "landmarc/csv.hpp"

namespace landmarc {

struct WindowSignals {
  std::int64_t index = 0;  // window number j of [j*W, (j+1)*W); 0 without windows
  double start_s = 0;
  std::vector<std::uint32_t> tags;  // TagTable indices, ascending
  Eigen::MatrixXd vectors;          // readers x tags.size(): column c is tags[c]'s vector
};

// Sums of one window's readings per (tag, reader). Tag indices are dense
// (TagTable), so a tag finds its cells through a vector indexed by tag, not a
// hash lookup; each heard tag's cells are `reader_count` consecutive sums.
class SignalAccumulator {
 public:
  SignalAccumulator(std::size_t reader_count, double missing_value)
      : readers_(reader_count), missing_(missing_value) {}

  // Room for tags below `tag_limit` without regrowing (capacity only: pages
  // never written cost no memory).
  void reserve(std::size_t tag_limit);
  void add(std::uint32_t tag, std::uint32_t reader, double value) {
    if (tag >= slot_of_.size()) slot_of_.resize(std::size_t{tag} + 1, kUnheard);
    std::uint32_t& slot = slot_of_[tag];
    if (slot == kUnheard) slot = open_slot(tag);
    const std::size_t cell = std::size_t{slot} * readers_ + reader;
    sums_[cell] += value;
    ++counts_[cell];
  }
  bool empty() const { return heard_.empty(); }
  std::size_t tag_count() const { return heard_.size(); }
  // The window's mean vectors; leaves the accumulator empty.
  WindowSignals take(std::int64_t index, double start_s);

 private:
  static constexpr std::uint32_t kUnheard = 0xFFFFFFFFu;
  std::uint32_t open_slot(std::uint32_t tag);

  std::size_t readers_;
  double missing_;
  std::vector<std::uint32_t> slot_of_;  // tag -> slot, kUnheard when not heard
  std::vector<std::uint32_t> heard_;    // slot -> tag, in the order first heard
  std::vector<double> sums_;            // slot * readers + reader
  std::vector<std::uint32_t> counts_;
};

// Largest |window number| accepted: up to 2^53 every window number and its
// start j*W are exact doubles, and j + 1 cannot overflow.
inline constexpr std::int64_t kMaxWindowIndex = std::int64_t{1} << 53;

// The window number floor(time_s / window_s), or nothing when it is not
// finite or beyond kMaxWindowIndex (a time such as 1e308 or -1e300, which a
// plain cast to int64 would turn into undefined behaviour).
std::optional<std::int64_t> window_index(double time_s, double window_s);

// Splits readings into windows (ascending); window_s absent = one window
// starting at the earliest reading. Readings whose window number is out of
// range are left out and counted in `out_of_range` when given.
std::vector<WindowSignals> window_signals(std::span<const Reading> readings,
                                          std::size_t reader_count, double missing_value,
                                          std::optional<double> window_s,
                                          std::size_t* out_of_range = nullptr);

// Reference matrix of the locator: one row per candidate reference tag.
struct ReferenceSet {
  Eigen::MatrixXd signals;                             // candidates x readers
  Eigen::Matrix<double, Eigen::Dynamic, 3> positions;  // candidates x 3
  std::vector<std::uint32_t> site_index;               // candidate row -> reference tag index
  std::size_t size() const { return site_index.size(); }
  // Heap bytes of the three arrays (what a kept calibration costs).
  std::size_t memory_bytes() const {
    return sizeof(double) * static_cast<std::size_t>(signals.size() + positions.size()) +
           sizeof(std::uint32_t) * site_index.capacity();
  }
};

// Latest vector θ of each reference tag (CONTRACT 5.3).
class CalibrationTable {
 public:
  CalibrationTable(const Site& site);

  // Takes the reference tags heard in this window; returns how many changed.
  std::size_t update(const WindowSignals& window);
  void set(std::uint32_t reference, const Eigen::Ref<const Eigen::VectorXd>& vector);
  bool heard(std::uint32_t reference) const { return heard_[reference]; }
  std::size_t heard_count() const;
  const Eigen::MatrixXd& vectors() const { return vectors_; }  // readers x references

  // Candidates in site order, optionally leaving one reference tag out.
  ReferenceSet candidates(std::optional<std::uint32_t> exclude = std::nullopt) const;

 private:
  const Site* site_;
  Eigen::MatrixXd vectors_;
  std::vector<bool> heard_;
};

}  // namespace landmarc
