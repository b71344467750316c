#pragma once
// The CSV files of CONTRACT sections 2-4: readings, ground truth, estimates.
// Bad rows are skipped and counted (the first few logged with file and line);
// a file that cannot be used at all (missing, empty, no usable header) throws
// CsvError, which the CLI turns into exit status 2.

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc {

class CsvError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Why a row was skipped.
enum class RejectReason : std::size_t {
  MissingField,
  BadTime,
  BadValue,
  UnknownReader,
  EmptyId,
  LineTooLong,
  OutOfRange,  // outside the physical range of the site's signal kind
  kCount
};
std::string_view to_string(RejectReason reason);

struct RejectCounts {
  std::array<std::size_t, static_cast<std::size_t>(RejectReason::kCount)> by_reason{};
  void add(RejectReason r) { ++by_reason[static_cast<std::size_t>(r)]; }
  std::size_t of(RejectReason r) const { return by_reason[static_cast<std::size_t>(r)]; }
  std::size_t total() const;
  std::string summary() const;  // "3 rows skipped (2 unknown reader, 1 bad value)"
};

struct Reading {
  double time_s;
  std::uint32_t reader;  // site reader index
  std::uint32_t tag;     // TagTable index
  double value;
};

// Grows without writing the new elements (a Reading is plain data), so that
// a read in parts writes each page of the result once, on its own thread.
template <class T>
struct UninitializedAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = UninitializedAllocator<U>;
  };
  UninitializedAllocator() = default;
  template <class U>
  UninitializedAllocator(const UninitializedAllocator<U>&) noexcept {}
  template <class U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};
using ReadingVector = std::vector<Reading, UninitializedAllocator<Reading>>;

struct ReadingsFile {
  ReadingVector readings;
  RejectCounts rejected;
};

// Strict number parsing shared by every text input: the whole field must be a
// finite decimal number.
std::optional<double> parse_finite(std::string_view text);
std::string_view trim(std::string_view s);

ReadingsFile read_readings(const std::filesystem::path& path, const Site& site, TagTable& tags);
// The same, a regular file read in parts of at least `min_part_bytes` on the
// pool's threads: the same rows, tag numbers, counts and logged rejects as
// the one-thread read.
ReadingsFile read_readings(const std::filesystem::path& path, const Site& site, TagTable& tags,
                           WorkerPool* pool, std::size_t min_part_bytes = std::size_t{1} << 20);

struct TruthRow {
  double time_s;
  Vec3 position;
};
struct TruthFile {
  std::map<std::string, std::vector<TruthRow>, std::less<>> by_tag;  // rows sorted by time
  RejectCounts rejected;
};
TruthFile read_truth(const std::filesystem::path& path);

struct Estimate {
  double window_start_s = 0;
  std::string tag_id;
  Vec3 position = Vec3::Zero();
  std::vector<std::string> neighbors;
};
struct EstimatesFile {
  std::vector<Estimate> estimates;
  RejectCounts rejected;
};
EstimatesFile read_estimates(const std::filesystem::path& path);
void write_estimates(const std::filesystem::path& path, const std::vector<Estimate>& estimates);
std::string estimates_header();
std::string format_estimate_row(const Estimate& e);
// The same row (no line break) appended to `out`.
void append_estimate_row(std::string& out, const Estimate& e);

// Shortest text that reads back as the same double, padded to at least 9
// significant digits (CONTRACT section 4).
std::string format_number(double v);
void append_number(std::string& out, double v);

}  // namespace landmarc
