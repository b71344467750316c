// The gateway's Protobuf ingest on arbitrary bytes: varint length-prefixed
// frames split from a stream, each parsed as a ReaderReport and decoded.
#include <google/protobuf/stubs/logging.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "fuzz_support.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/site.hpp"

namespace {
const landmarc::Site& site() {
  return landmarc::fuzz::small_site(landmarc::SignalKind::PowerLevel);
}
}  // namespace

extern "C" int LLVMFuzzerInitialize(int*, char***) {
  google::protobuf::SetLogHandler(nullptr);  // each invalid UTF-8 string would be logged
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  using landmarc::gateway::FrameSplitter;
  FrameSplitter splitter(1024);
  const std::size_t third = size / 3;
  std::string frame;
  for (const auto& piece :
       {std::string_view(reinterpret_cast<const char*>(data), third),
        std::string_view(reinterpret_cast<const char*>(data) + third, size - third)}) {
    splitter.append(piece);
    for (;;) {
      const auto status = splitter.next(frame);
      if (status == FrameSplitter::Status::NeedMore) break;
      if (status != FrameSplitter::Status::Frame) return 0;  // final for the connection
      landmarc::ingest::ReaderReport report;
      if (!report.ParseFromString(frame)) continue;  // counted as malformed by the gateway
      std::vector<landmarc::gateway::RawDetection> out;
      const auto r = landmarc::gateway::decode_report(report, site(), 100.0, out);
      if (r == landmarc::gateway::Reject::None)
        for (const auto& d : out)
          if (d.reader >= site().reader_count() || !std::isfinite(d.value) ||
              !std::isfinite(d.time_s))
            __builtin_trap();
    }
  }
  return 0;
}
