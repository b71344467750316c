// The readings CSV reader (header, rows, every rejection) on arbitrary bytes,
// through its public API: the bytes are the file. The same file is also read
// in parts of a few bytes on two threads, which must give exactly what the
// one-thread read gives: rows, tag numbers, reject counts, or the same error.
#include <spdlog/spdlog.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>

#include "fuzz_support.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"
#include "landmarc/worker_pool.hpp"

namespace {

const landmarc::Site& site() { return landmarc::fuzz::small_site(landmarc::SignalKind::RssiDbm); }

// An in-memory file the reader opens by path, like any other.
int memory_file() {
  static const int fd = ::memfd_create("readings.csv", 0);
  return fd;
}

}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  spdlog::set_level(spdlog::level::off);  // every bad row would be logged
  return 0;
}

namespace {

// What one read gave: the file, or the error it was refused with.
struct Outcome {
  std::optional<landmarc::ReadingsFile> file;
  std::vector<std::string> tag_ids;  // the table after the read
  std::string error;
};

Outcome read(const std::string& path, landmarc::WorkerPool* pool, std::size_t part_bytes) {
  Outcome out;
  landmarc::TagTable tags(site());
  try {
    out.file = pool ? landmarc::read_readings(path, site(), tags, pool, part_bytes)
                    : landmarc::read_readings(path, site(), tags);
  } catch (const landmarc::CsvError& e) {
    out.error = e.what();
  }
  for (std::uint32_t i = 0; i < tags.size(); ++i) out.tag_ids.push_back(tags.id(i));
  return out;
}

bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const int fd = memory_file();
  if (fd < 0 || ::ftruncate(fd, 0) != 0) return 0;
  if (size && ::pwrite(fd, data, size, 0) != static_cast<ssize_t>(size)) return 0;
  const std::string path = "/proc/self/fd/" + std::to_string(fd);
  const Outcome one = read(path, nullptr, 0);
  if (one.file) {
    for (const auto& r : one.file->readings) {
      if (!std::isfinite(r.time_s) || !std::isfinite(r.value)) __builtin_trap();
      if (r.reader >= site().reader_count()) __builtin_trap();
    }
  }
  // Parts as small as the input allows, so that part boundaries fall inside
  // rows, quotes and line ends.
  static landmarc::WorkerPool pool(2);
  const Outcome parts = read(path, &pool, 1 + size % 13);
  if (one.file.has_value() != parts.file.has_value() || one.error != parts.error) __builtin_trap();
  if (!one.file) return 0;
  const auto& a = one.file->readings;
  const auto& b = parts.file->readings;
  if (a.size() != b.size() || one.tag_ids != parts.tag_ids) __builtin_trap();
  for (std::size_t i = 0; i < a.size(); ++i)
    if (!same_bits(a[i].time_s, b[i].time_s) || a[i].reader != b[i].reader ||
        a[i].tag != b[i].tag || !same_bits(a[i].value, b[i].value))
      __builtin_trap();
  if (one.file->rejected.by_reason != parts.file->rejected.by_reason) __builtin_trap();
  return 0;
}
