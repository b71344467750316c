// The readings CSV reader (header, rows, every rejection) on arbitrary bytes,
// through its public API: the bytes are the file.
#include <spdlog/spdlog.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_support.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"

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

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const int fd = memory_file();
  if (fd < 0 || ::ftruncate(fd, 0) != 0) return 0;
  if (size && ::pwrite(fd, data, size, 0) != static_cast<ssize_t>(size)) return 0;
  const std::string path = "/proc/self/fd/" + std::to_string(fd);
  landmarc::TagTable tags(site());
  try {
    const auto file = landmarc::read_readings(path, site(), tags);
    for (const auto& r : file.readings) {
      if (!std::isfinite(r.time_s) || !std::isfinite(r.value)) __builtin_trap();
      if (r.reader >= site().reader_count()) __builtin_trap();
    }
  } catch (const landmarc::CsvError&) {
  }
  return 0;
}
