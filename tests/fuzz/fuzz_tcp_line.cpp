// The gateway's text protocol on arbitrary bytes: the line splitter of a TCP
// stream, then every line through the parser.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>

#include "fuzz_support.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/site.hpp"

namespace {
const landmarc::Site& site() {
  return landmarc::fuzz::small_site(landmarc::SignalKind::PowerLevel);
}
}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using landmarc::gateway::LineSplitter;
  LineSplitter splitter(256);
  // Arrives in two pieces, as TCP may split it anywhere.
  const std::size_t half = size / 2;
  std::string line;
  for (const auto& piece :
       {std::string_view(reinterpret_cast<const char*>(data), half),
        std::string_view(reinterpret_cast<const char*>(data) + half, size - half)}) {
    splitter.append(piece);
    for (;;) {
      const auto status = splitter.next(line);
      if (status == LineSplitter::Status::NeedMore) break;
      if (status == LineSplitter::Status::Oversized) return 0;  // final for the connection
      landmarc::gateway::RawDetection d;
      std::string unknown;
      const auto r = landmarc::gateway::parse_text_line(line, site(), 100.0, d, &unknown);
      if (r == landmarc::gateway::Reject::None &&
          (d.reader >= site().reader_count() || !std::isfinite(d.value) ||
           !std::isfinite(d.time_s) || d.tag_id.empty()))
        __builtin_trap();
    }
  }
  return 0;
}
