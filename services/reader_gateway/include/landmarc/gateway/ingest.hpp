#pragma once
// Decoding what readers send over TCP, without any networking or DDS:
// the text line protocol `reader_id,tag_id,value[,time_s]`, varint
// length-delimited Protobuf ReaderReport frames, and power-level scan cycles.

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "landmarc/site.hpp"
#include "reader_report.pb.h"

namespace landmarc::gateway {

// One decoded detection, reader given by site index.
struct RawDetection {
  std::uint32_t reader = 0;
  std::string tag_id;
  double value = 0;
  double time_s = 0;
};

enum class Reject {
  None,
  MissingField,    // fewer than 3 fields, or more than 4
  BadValue,        // value not a finite number
  BadTime,         // time_s not a finite number
  EmptyId,         // empty reader or tag id, or an id longer than 64 bytes
  UnknownReader,   // reader id not in the site
  MalformedFrame,  // Protobuf frame that does not parse
  BadPowerLevel,   // scan power level outside 1..8
  Truncated,       // connection closed in the middle of a frame or line
  WrongReader,     // another reader than the one the connection authenticated as
  OutOfRange,      // value outside the physical range of the site's signal
  ClockSkew,       // event time too far from the receive clock (--max-clock-skew)
  MalformedJson,   // a JSON payload that does not parse, or not an object/array
  WrongType,       // a JSON field of the wrong type (a string rssi, ...)
  UnknownTag,      // a tag id neither mapped nor in the site (MQTT/HTTP formats)
  Oversized,       // a payload larger than the source's limit
  BadTopic,        // an MQTT topic without the ids the format needs
  kCount
};
std::string_view to_string(Reject r);
// The cause label on /metrics: unknown_reader, wrong_reader, out_of_range,
// clock_skew, or bad_input for input that does not parse.
std::string_view metric_label(Reject r);

// Per-reason counters.
struct RejectTally {
  std::uint64_t by_reason[static_cast<int>(Reject::kCount)] = {};
  void add(Reject r, std::uint64_t n = 1) { by_reason[static_cast<int>(r)] += n; }
  std::uint64_t total() const;
  std::string summary() const;  // "2 malformed frame, 1 unknown reader" or "none"
};

inline constexpr std::size_t kMaxIdLength = 64;

// Parses one text line (without its line break). `now_s` is used when the
// line has no time field. On a reject, `unknown_reader` receives the id when
// the reason is UnknownReader.
Reject parse_text_line(std::string_view line, const Site& site, double now_s, RawDetection& out,
                       std::string* unknown_reader = nullptr);

// Turns a ReaderReport into detections. Power-level scans become one
// detection per tag with the lowest power level (shortest range) that heard
// it, stamped with the report's time. Returns the first reject reason met
// (the report is then dropped whole) or None.
Reject decode_report(const ingest::ReaderReport& report, const Site& site, double now_s,
                     std::vector<RawDetection>& out, std::string* unknown_reader = nullptr);

// Splits a byte stream into varint length-prefixed frames.
class FrameSplitter {
 public:
  enum class Status { NeedMore, Frame, Oversized, BadLength };
  explicit FrameSplitter(std::size_t max_frame) : max_frame_(max_frame) {}

  void append(std::string_view bytes) { buffer_.append(bytes); }
  // Next complete frame into `frame`. Oversized / BadLength are final for
  // the connection (the stream cannot be resynchronised).
  Status next(std::string& frame);
  std::size_t buffered() const { return buffer_.size() - offset_; }

 private:
  std::string buffer_;
  std::size_t offset_ = 0;
  std::size_t max_frame_;
};

// Splits a byte stream into lines (LF or CR LF).
class LineSplitter {
 public:
  enum class Status { NeedMore, Line, Oversized };
  explicit LineSplitter(std::size_t max_line) : max_line_(max_line) {}
  void append(std::string_view bytes) { buffer_.append(bytes); }
  Status next(std::string& line);
  std::size_t buffered() const { return buffer_.size() - offset_; }

 private:
  std::string buffer_;
  std::size_t offset_ = 0;
  std::size_t max_line_;
};

// Appends the varint length prefix and the serialized report (for clients
// and tests).
void append_frame(const ingest::ReaderReport& report, std::string& out);

}  // namespace landmarc::gateway
