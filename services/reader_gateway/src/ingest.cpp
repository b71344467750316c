#include "landmarc/gateway/ingest.hpp"

#include <fmt/format.h>

#include <cmath>
#include <map>

#include "landmarc/csv.hpp"

namespace landmarc::gateway {

std::string_view to_string(Reject r) {
  switch (r) {
    case Reject::None:
      return "none";
    case Reject::MissingField:
      return "missing field";
    case Reject::BadValue:
      return "bad value";
    case Reject::BadTime:
      return "bad time";
    case Reject::EmptyId:
      return "bad id";
    case Reject::UnknownReader:
      return "unknown reader";
    case Reject::MalformedFrame:
      return "malformed frame";
    case Reject::BadPowerLevel:
      return "bad power level";
    case Reject::Truncated:
      return "truncated";
    case Reject::WrongReader:
      return "wrong reader";
    case Reject::OutOfRange:
      return "value out of range";
    case Reject::ClockSkew:
      return "time outside clock skew";
    case Reject::MalformedJson:
      return "malformed json";
    case Reject::WrongType:
      return "wrong type";
    case Reject::UnknownTag:
      return "unknown tag";
    case Reject::Oversized:
      return "oversized";
    case Reject::BadTopic:
      return "bad topic";
    case Reject::kCount:
      break;
  }
  return "?";
}

std::string_view metric_label(Reject r) {
  switch (r) {
    case Reject::UnknownReader:
      return "unknown_reader";
    case Reject::WrongReader:
      return "wrong_reader";
    case Reject::OutOfRange:
      return "out_of_range";
    case Reject::ClockSkew:
      return "clock_skew";
    case Reject::MalformedJson:
      return "malformed_json";
    case Reject::WrongType:
      return "wrong_type";
    case Reject::UnknownTag:
      return "unknown_tag";
    case Reject::Oversized:
      return "oversized";
    case Reject::BadTopic:
      return "bad_topic";
    default:
      return "bad_input";
  }
}

std::uint64_t RejectTally::total() const {
  std::uint64_t t = 0;
  for (auto n : by_reason) t += n;
  return t;
}

std::string RejectTally::summary() const {
  std::string out;
  for (int i = 1; i < static_cast<int>(Reject::kCount); ++i) {
    if (!by_reason[i]) continue;
    if (!out.empty()) out += ", ";
    out += fmt::format("{} {}", by_reason[i], to_string(static_cast<Reject>(i)));
  }
  return out.empty() ? "none" : out;
}

namespace {

bool valid_id(std::string_view id) { return !id.empty() && id.size() <= kMaxIdLength; }

Reject resolve_reader(std::string_view id, const Site& site, std::uint32_t& index,
                      std::string* unknown) {
  if (!valid_id(id)) return Reject::EmptyId;
  auto r = site.reader_index(id);
  if (!r) {
    if (unknown) *unknown = std::string(id);
    return Reject::UnknownReader;
  }
  index = *r;
  return Reject::None;
}

}  // namespace

Reject parse_text_line(std::string_view line, const Site& site, double now_s, RawDetection& out,
                       std::string* unknown_reader) {
  std::string_view fields[4];
  std::size_t n = 0, start = 0;
  while (true) {
    const auto comma = line.find(',', start);
    if (n == 4) return Reject::MissingField;  // a fifth field
    fields[n++] =
        trim(line.substr(start, comma == std::string_view::npos ? line.npos : comma - start));
    if (comma == std::string_view::npos) break;
    start = comma + 1;
  }
  if (n < 3) return Reject::MissingField;
  if (!valid_id(fields[1])) return Reject::EmptyId;
  auto value = parse_finite(fields[2]);
  if (!value) return Reject::BadValue;
  double time_s = now_s;
  if (n == 4) {
    auto t = parse_finite(fields[3]);
    if (!t) return Reject::BadTime;
    time_s = *t;
  }
  if (auto r = resolve_reader(fields[0], site, out.reader, unknown_reader); r != Reject::None)
    return r;
  out.tag_id.assign(fields[1]);
  out.value = *value;
  out.time_s = time_s;
  return Reject::None;
}

Reject decode_report(const ingest::ReaderReport& report, const Site& site, double now_s,
                     std::vector<RawDetection>& out, std::string* unknown_reader) {
  std::uint32_t reader = 0;
  if (auto r = resolve_reader(report.reader_id(), site, reader, unknown_reader); r != Reject::None)
    return r;
  const double report_time = report.has_time_s() ? report.time_s() : now_s;
  if (!std::isfinite(report_time)) return Reject::BadTime;
  const auto first = out.size();
  for (const auto& d : report.detections()) {
    if (!valid_id(d.tag_id())) return out.resize(first), Reject::EmptyId;
    if (!std::isfinite(d.value())) return out.resize(first), Reject::BadValue;
    const double t = d.has_time_s() ? d.time_s() : report_time;
    if (!std::isfinite(t)) return out.resize(first), Reject::BadTime;
    out.push_back({reader, d.tag_id(), d.value(), t});
  }
  // Scan decoding: a tag heard at several ranges in one cycle is as close as
  // the shortest of them says.
  std::map<std::string, std::uint32_t> level_of;
  for (const auto& scan : report.scan()) {
    if (scan.power_level() < 1 || scan.power_level() > 8)
      return out.resize(first), Reject::BadPowerLevel;
    for (const auto& tag : scan.tag_ids()) {
      if (!valid_id(tag)) return out.resize(first), Reject::EmptyId;
      auto [it, inserted] = level_of.try_emplace(tag, scan.power_level());
      if (!inserted && scan.power_level() < it->second) it->second = scan.power_level();
    }
  }
  for (const auto& [tag, level] : level_of)
    out.push_back({reader, tag, static_cast<double>(level), report_time});
  return Reject::None;
}

FrameSplitter::Status FrameSplitter::next(std::string& frame) {
  // Compact once the consumed prefix dominates, to keep appends cheap.
  if (offset_ > 4096 && offset_ * 2 > buffer_.size()) {
    buffer_.erase(0, offset_);
    offset_ = 0;
  }
  std::uint64_t length = 0;
  std::size_t i = offset_;
  int shift = 0;
  while (true) {
    if (i >= buffer_.size()) return Status::NeedMore;
    const auto byte = static_cast<unsigned char>(buffer_[i++]);
    length |= static_cast<std::uint64_t>(byte & 0x7f) << shift;
    if (!(byte & 0x80)) break;
    shift += 7;
    if (shift >= 35) return Status::BadLength;  // longer than any frame we accept
  }
  if (length > max_frame_) return Status::Oversized;
  if (buffer_.size() - i < length) return Status::NeedMore;
  frame.assign(buffer_, i, length);
  offset_ = i + length;
  return Status::Frame;
}

LineSplitter::Status LineSplitter::next(std::string& line) {
  if (offset_ > 4096 && offset_ * 2 > buffer_.size()) {
    buffer_.erase(0, offset_);
    offset_ = 0;
  }
  const auto nl = buffer_.find('\n', offset_);
  if (nl == std::string::npos) {
    return buffer_.size() - offset_ > max_line_ ? Status::Oversized : Status::NeedMore;
  }
  if (nl - offset_ > max_line_) return Status::Oversized;
  std::size_t end = nl;
  if (end > offset_ && buffer_[end - 1] == '\r') --end;
  line.assign(buffer_, offset_, end - offset_);
  offset_ = nl + 1;
  return Status::Line;
}

void append_frame(const ingest::ReaderReport& report, std::string& out) {
  std::string body = report.SerializeAsString();
  std::uint64_t n = body.size();
  do {
    unsigned char byte = n & 0x7f;
    n >>= 7;
    if (n) byte |= 0x80;
    out.push_back(static_cast<char>(byte));
  } while (n);
  out += body;
}

}  // namespace landmarc::gateway
