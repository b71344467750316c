#include "landmarc/csv.hpp"

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <span>
#include <unordered_map>

#include <fcntl.h>
#include <unistd.h>

#include "landmarc/huge_pages.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/line_reader.hpp"

namespace landmarc {
namespace {

constexpr std::size_t kLoggedRejects = 5;

std::vector<std::string_view> split(std::string_view line, char sep = ',') {
  std::vector<std::string_view> out;
  std::size_t start = 0;
  while (true) {
    auto pos = line.find(sep, start);
    out.push_back(trim(line.substr(start, pos == std::string_view::npos ? pos : pos - start)));
    if (pos == std::string_view::npos) break;
    start = pos + 1;
  }
  return out;
}

// The first `limit` comma-separated fields of `line`, trimmed, into `out`
// (whose capacity is reused from row to row); returns how many there were.
std::size_t split_fields(std::string_view line, std::size_t limit,
                         std::vector<std::string_view>& out) {
  out.clear();
  const char* p = line.data();
  const char* const end = p + line.size();
  while (out.size() < limit) {
    const void* comma = std::memchr(p, ',', static_cast<std::size_t>(end - p));
    const char* stop = comma != nullptr ? static_cast<const char*>(comma) : end;
    out.push_back(trim(std::string_view(p, static_cast<std::size_t>(stop - p))));
    if (comma == nullptr) break;
    p = stop + 1;
  }
  return out.size();
}

// Column positions of a header, checked against the columns a format needs.
class Header {
 public:
  Header(LineReader& reader, const std::filesystem::path& path,
         std::initializer_list<std::string_view> required,
         std::initializer_list<std::string_view> optional = {}) {
    std::string_view line;
    LineReader::Status status;
    // Blank lines before the header are tolerated; nothing else is.
    while ((status = reader.next(line)) == LineReader::Status::Line && trim(line).empty()) {
    }
    if (status == LineReader::Status::End)
      throw CsvError(fmt::format("{}: empty file, expected the header '{}'", path.string(),
                                 fmt::join(required, ",")));
    if (status == LineReader::Status::TooLong)
      throw CsvError(fmt::format("{}:{}: header line longer than {} bytes", path.string(),
                                 reader.line_number(), LineReader::kDefaultMaxLine));
    std::string_view text = line;
    if (text.starts_with("\xEF\xBB\xBF")) text.remove_prefix(3);  // UTF-8 byte order mark
    auto names = split(text);
    for (auto name : required) {
      auto it = std::find(names.begin(), names.end(), name);
      if (it == names.end())
        throw CsvError(fmt::format("{}:{}: missing column '{}' (header is '{}')", path.string(),
                                   reader.line_number(), name, text));
      columns_.push_back(static_cast<std::size_t>(it - names.begin()));
    }
    for (auto name : optional) {
      auto it = std::find(names.begin(), names.end(), name);
      columns_.push_back(it == names.end() ? kAbsent
                                           : static_cast<std::size_t>(it - names.begin()));
    }
  }
  static constexpr std::size_t kAbsent = static_cast<std::size_t>(-1);
  std::size_t operator[](std::size_t i) const { return columns_[i]; }
  std::size_t needed() const {
    std::size_t n = 0;
    for (auto c : columns_)
      if (c != kAbsent) n = std::max(n, c + 1);
    return n;
  }

 private:
  std::vector<std::size_t> columns_;
};

// A rejected row as the log names it.
struct KeptReject {
  std::size_t line;
  RejectReason reason;
  std::string detail;
};

// Counts rejected rows and keeps the first few to be logged with file:line
// once the file has been read (so that a file read in several parts logs
// the same rows as one read from start to end).
class RejectLog {
 public:
  explicit RejectLog(RejectCounts& counts) : counts_(counts) {}
  void reject(std::size_t line, RejectReason reason, std::string_view detail = {}) {
    counts_.add(reason);
    if (kept_.size() < kLoggedRejects) kept_.push_back({line, reason, std::string(detail)});
  }
  const std::vector<KeptReject>& kept() const { return kept_; }

 private:
  RejectCounts& counts_;
  std::vector<KeptReject> kept_;
};

void log_rejects(const std::filesystem::path& path, const std::vector<KeptReject>& kept,
                 const RejectCounts& counts) {
  for (std::size_t i = 0; i < kept.size() && i < kLoggedRejects; ++i)
    spdlog::warn("{}:{}: row skipped: {}{}{}", path.string(), kept[i].line,
                 to_string(kept[i].reason), kept[i].detail.empty() ? "" : ": ",
                 escape_for_log(kept[i].detail));
  if (counts.total() > 0) spdlog::warn("{}: {}", path.string(), counts.summary());
}

// Iterates the data rows of a CSV file, skipping blank and over-long lines.
template <typename RowFn>
void for_each_row(LineReader& reader, const Header& header, RejectLog& log, RowFn&& fn) {
  std::string_view line;
  std::vector<std::string_view> fields;
  const std::size_t needed = header.needed();
  fields.reserve(needed);
  while (true) {
    auto status = reader.next(line);
    if (status == LineReader::Status::End) break;
    if (status == LineReader::Status::TooLong) {
      log.reject(reader.line_number(), RejectReason::LineTooLong);
      continue;
    }
    if (trim(line).empty()) continue;
    if (split_fields(line, needed, fields) < needed) {
      log.reject(reader.line_number(), RejectReason::MissingField,
                 fmt::format("{} fields, expected {}", fields.size(), needed));
      continue;
    }
    fn(fields, reader.line_number());
  }
}

// The same, then the rejects logged.
template <typename RowFn>
void for_each_row(LineReader& reader, const std::filesystem::path& path, const Header& header,
                  RejectCounts& counts, RowFn&& fn) {
  RejectLog log(counts);
  for_each_row(reader, header, log, [&](const auto& f, std::size_t line) { fn(f, line, log); });
  log_rejects(path, log.kept(), counts);
}

struct IdHash {
  using is_transparent = void;
  std::size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
};

// The rows of one run of lines of a readings file. Tags come from the table
// (read only, so that several runs share it) or, when not in it, are
// numbered on from its size in the order first seen here.
struct ReadingsPart {
  ReadingVector readings;
  // When set, rows go to slot[0 .. slot_size) first (a part's own stretch of
  // the result), then on to `readings`.
  Reading* slot = nullptr;
  std::size_t slot_size = 0;
  std::size_t in_slot = 0;
  RejectCounts rejected;
  std::vector<KeptReject> kept;
  std::vector<std::string> new_tags;
  std::size_t lines = 0;  // lines read, for the line numbers of the next part
};

void parse_readings(LineReader& reader, const Header& header, const Site& site,
                    const TagTable& tags, std::size_t reserve, ReadingsPart& out) {
  if (out.slot == nullptr) {
    out.readings.reserve(reserve);
    advise_huge_pages(out.readings.data(), out.readings.capacity() * sizeof(Reading));
  }
  RejectLog log(out.rejected);
  const ValueRange range = physical_range(site.signal);
  const auto first_new = static_cast<std::uint32_t>(tags.size());
  std::unordered_map<std::string, std::uint32_t, IdHash, std::equal_to<>> new_index;
  // Consecutive rows mostly repeat a tag (one tag heard by every reader), so
  // the last id's index is kept to skip the hash lookup.
  std::string last_tag;
  std::uint32_t last_tag_index = 0;
  bool have_last_tag = false;
  std::size_t next_reader = 0;
  for_each_row(reader, header, log, [&](const auto& f, std::size_t line) {
    auto time = parse_finite(f[header[0]]);
    if (!time) return log.reject(line, RejectReason::BadTime, f[header[0]]);
    // Files list the readers in a cycle, so the reader after the last one is
    // tried before the hash lookup.
    const std::string_view reader_id = f[header[1]];
    std::optional<std::uint32_t> reader_index;
    if (next_reader < site.readers.size() && site.readers[next_reader].id == reader_id)
      reader_index = static_cast<std::uint32_t>(next_reader);
    else
      reader_index = site.reader_index(reader_id);
    if (!reader_index) return log.reject(line, RejectReason::UnknownReader, reader_id);
    next_reader = *reader_index + 1 == site.readers.size() ? 0 : *reader_index + 1;
    const std::string_view tag_id = f[header[2]];
    if (tag_id.empty()) return log.reject(line, RejectReason::EmptyId, "tag_id");
    auto value = parse_finite(f[header[3]]);
    if (!value) return log.reject(line, RejectReason::BadValue, f[header[3]]);
    if (!range.contains(*value)) return log.reject(line, RejectReason::OutOfRange, f[header[3]]);
    if (!have_last_tag || tag_id != last_tag) {
      last_tag.assign(tag_id);
      if (const auto known = tags.find(tag_id)) {
        last_tag_index = *known;
      } else {
        const auto next = first_new + static_cast<std::uint32_t>(out.new_tags.size());
        const auto [it, inserted] = new_index.try_emplace(last_tag, next);
        if (inserted) out.new_tags.push_back(last_tag);
        last_tag_index = it->second;
      }
      have_last_tag = true;
    }
    if (out.in_slot < out.slot_size)
      out.slot[out.in_slot++] = {*time, *reader_index, last_tag_index, *value};
    else
      out.readings.push_back({*time, *reader_index, last_tag_index, *value});
  });
  out.kept = log.kept();
  out.lines = reader.line_number();
}

constexpr std::size_t kMaxReserve = std::size_t{1} << 25;

// Offsets that cut [begin, size) into about `parts` runs of whole lines: each
// cut is just after a line break (the last run ends at the end of the file,
// wherever that is by the time it is read).
std::vector<std::size_t> line_cuts(const std::filesystem::path& path, std::size_t begin,
                                   std::size_t size, std::size_t parts) {
  std::vector<std::size_t> cuts{begin};
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return cuts;
  char buf[4096];
  for (std::size_t i = 1; i < parts; ++i) {
    std::size_t at = std::max(cuts.back(), begin + (size - begin) / parts * i);
    // The cut follows the first line break at or after byte at - 1.
    if (at > begin) --at;
    std::size_t cut = SIZE_MAX;
    while (cut == SIZE_MAX) {
      const ssize_t n = ::pread(fd, buf, sizeof buf, static_cast<off_t>(at));
      if (n <= 0) break;
      if (const void* nl = std::memchr(buf, '\n', static_cast<std::size_t>(n)))
        cut = at + static_cast<std::size_t>(static_cast<const char*>(nl) - buf) + 1;
      at += static_cast<std::size_t>(n);
    }
    if (cut == SIZE_MAX || cut >= size) break;
    if (cut > cuts.back()) cuts.push_back(cut);
  }
  ::close(fd);
  return cuts;
}

// Line breaks in [begin, end) of the file, plus one for a last line without
// one when end is the end of the file: no part of it can hold more rows.
std::size_t count_lines(const std::filesystem::path& path, std::size_t begin, std::size_t end) {
  const int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) return 0;
  const auto buf = std::make_unique_for_overwrite<char[]>(LineReader::kRangeChunk);
  std::size_t lines = 0;
  char last = '\n';
  for (std::size_t at = begin; at < end;) {
    const ssize_t n =
        ::pread(fd, buf.get(), std::min(LineReader::kRangeChunk, end - at), static_cast<off_t>(at));
    if (n <= 0) break;
    lines += static_cast<std::size_t>(std::count(buf.get(), buf.get() + n, '\n'));
    last = buf[static_cast<std::size_t>(n) - 1];
    at += static_cast<std::size_t>(n);
  }
  ::close(fd);
  return lines + (last != '\n' ? 1 : 0);
}

}  // namespace

std::string_view to_string(RejectReason reason) {
  switch (reason) {
    case RejectReason::MissingField:
      return "missing field";
    case RejectReason::BadTime:
      return "bad time";
    case RejectReason::BadValue:
      return "bad value";
    case RejectReason::UnknownReader:
      return "unknown reader";
    case RejectReason::EmptyId:
      return "empty id";
    case RejectReason::LineTooLong:
      return "line too long";
    case RejectReason::OutOfRange:
      return "value out of range";
    case RejectReason::kCount:
      break;
  }
  return "?";
}

std::size_t RejectCounts::total() const {
  std::size_t n = 0;
  for (auto c : by_reason) n += c;
  return n;
}

std::string RejectCounts::summary() const {
  std::vector<std::string> parts;
  for (std::size_t i = 0; i < by_reason.size(); ++i)
    if (by_reason[i] > 0)
      parts.push_back(fmt::format("{} {}", by_reason[i], to_string(static_cast<RejectReason>(i))));
  return fmt::format("{} rows skipped ({})", total(), fmt::join(parts, ", "));
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && (s.front() == ' ' || s.front() == '\t')) s.remove_prefix(1);
  while (!s.empty() && (s.back() == ' ' || s.back() == '\t' || s.back() == '\r'))
    s.remove_suffix(1);
  return s;
}

std::optional<double> parse_finite(std::string_view text) {
  text = trim(text);
  if (text.empty()) return std::nullopt;
  if (text.front() == '+') text.remove_prefix(1);
  double v = 0;
  auto [end, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || end != text.data() + text.size() || !std::isfinite(v))
    return std::nullopt;
  return v;
}

ReadingsFile read_readings(const std::filesystem::path& path, const Site& site, TagTable& tags) {
  return read_readings(path, site, tags, nullptr);
}

ReadingsFile read_readings(const std::filesystem::path& path, const Site& site, TagTable& tags,
                           WorkerPool* pool, std::size_t min_part_bytes) {
  LineReader reader(path);
  Header header(reader, path, {"time_s", "reader_id", "tag_id", "value"});
  const std::size_t size = reader.size_hint();  // 0 for a pipe: read in one part
  const std::size_t data = reader.offset() < size ? size - reader.offset() : 0;
  std::size_t parts = 1;
  if (pool != nullptr && pool->size() > 1 && data > 0)
    // Two parts per thread, so that a core another process holds slows
    // the read down by less than its share.
    parts = std::clamp<std::size_t>(data / std::max<std::size_t>(min_part_bytes, 1), 1,
                                    2 * std::size_t{pool->size()});
  // Read in one part: a row takes at least 8 bytes ("0,R,T,1\n"), so the
  // vector never regrows; the pages of capacity a file does not use are
  // never touched, so they cost address space, not memory.
  const std::size_t whole = std::min<std::size_t>(size / 8 + 1, kMaxReserve);
  std::vector<ReadingsPart> part;
  std::size_t first_line = 0;  // of the first part, counted from the top of the file
  ReadingsFile out;
  // Where each part's stretch of out.readings begins, when parts are read.
  std::vector<std::size_t> slot_at;
  if (parts > 1) {
    const auto cuts = line_cuts(path, reader.offset(), size, parts);
    part.resize(cuts.size());
    first_line = reader.line_number();
    spdlog::debug("{}: read in {} parts on {} threads", path.string(), cuts.size(), pool->size());
    // Each part's lines counted first, so that every part writes its rows
    // straight into its own stretch of one result: no part copied after,
    // and no page of memory written twice.
    std::vector<std::size_t> lines(cuts.size());
    pool->parallel_for(cuts.size(), [&](std::size_t i) {
      lines[i] = count_lines(path, cuts[i], i + 1 == cuts.size() ? size : cuts[i + 1]);
    });
    slot_at.assign(cuts.size() + 1, 0);
    for (std::size_t i = 0; i < cuts.size(); ++i) slot_at[i + 1] = slot_at[i] + lines[i];
    out.readings.resize(slot_at.back());  // not written here
    advise_huge_pages(out.readings.data(), out.readings.size() * sizeof(Reading));
    pool->parallel_for(cuts.size(), [&](std::size_t i) {
      const bool last = i + 1 == cuts.size();
      LineReader range(path, cuts[i], last ? SIZE_MAX : cuts[i + 1]);
      part[i].slot = out.readings.data() + slot_at[i];
      part[i].slot_size = lines[i];
      parse_readings(range, header, site, tags, 0, part[i]);
    });
  } else {
    part.resize(1);
    parse_readings(reader, header, site, tags, whole, part[0]);
  }

  // Parts in file order: tags first seen in a part take the next indices
  // unless an earlier part saw them, as one read from start to end numbers
  // them; line numbers run on from the part before.
  std::vector<KeptReject> kept;
  const auto first_new = static_cast<std::uint32_t>(tags.size());
  std::vector<std::uint32_t> index_of_new;
  for (std::size_t i = 0; i < part.size(); ++i) {
    auto& p = part[i];
    index_of_new.clear();
    bool renumbered = false;
    for (std::size_t t = 0; t < p.new_tags.size(); ++t) {
      index_of_new.push_back(tags.intern(p.new_tags[t]));
      renumbered = renumbered || index_of_new.back() != first_new + t;
    }
    if (renumbered) {
      auto renumber = [&](std::span<Reading> rows) {
        for (auto& r : rows)
          if (r.tag >= first_new) r.tag = index_of_new[r.tag - first_new];
      };
      renumber({p.slot, p.in_slot});
      renumber(p.readings);
    }
    if (slot_at.empty()) out.readings = std::move(p.readings);  // read in one part
    for (std::size_t r = 0; r < out.rejected.by_reason.size(); ++r)
      out.rejected.by_reason[r] += p.rejected.by_reason[r];
    for (auto& k : p.kept) {
      k.line += first_line;
      kept.push_back(std::move(k));
    }
    first_line += p.lines;
  }
  if (!slot_at.empty()) {  // read in parts (line_cuts may have found only one)
    const bool spilled = std::any_of(part.begin(), part.end(),
                                     [](const ReadingsPart& p) { return !p.readings.empty(); });
    if (!spilled) {
      // Skipped lines leave a part's stretch short: the later rows move
      // down (to lower addresses, so a forward copy is safe).
      std::size_t n = part[0].in_slot;
      for (std::size_t i = 1; i < part.size(); ++i) {
        const Reading* from = out.readings.data() + slot_at[i];
        if (n != slot_at[i]) std::copy(from, from + part[i].in_slot, out.readings.data() + n);
        n += part[i].in_slot;
      }
      out.readings.resize(n);
    } else {
      // A part held more rows than its lines counted (the file grew while
      // it was read): the rows assembled anew, in file order.
      ReadingVector all;
      std::size_t n = 0;
      for (const auto& p : part) n += p.in_slot + p.readings.size();
      all.reserve(n);
      for (const auto& p : part) {
        all.insert(all.end(), p.slot, p.slot + p.in_slot);
        all.insert(all.end(), p.readings.begin(), p.readings.end());
      }
      out.readings = std::move(all);
    }
  }
  log_rejects(path, kept, out.rejected);
  return out;
}

TruthFile read_truth(const std::filesystem::path& path) {
  LineReader reader(path);
  Header header(reader, path, {"time_s", "tag_id", "x", "y"}, {"z"});
  TruthFile out;
  for_each_row(reader, path, header, out.rejected, [&](const auto& f, std::size_t line, auto& log) {
    auto time = parse_finite(f[header[0]]);
    if (!time) return log.reject(line, RejectReason::BadTime, f[header[0]]);
    if (f[header[1]].empty()) return log.reject(line, RejectReason::EmptyId, "tag_id");
    auto x = parse_finite(f[header[2]]);
    auto y = parse_finite(f[header[3]]);
    std::optional<double> z = 0.0;
    if (header[4] != Header::kAbsent && header[4] < f.size() && !f[header[4]].empty())
      z = parse_finite(f[header[4]]);
    if (!x || !y || !z) return log.reject(line, RejectReason::BadValue, "x, y or z");
    out.by_tag[std::string(f[header[1]])].push_back({*time, Vec3(*x, *y, *z)});
  });
  for (auto& [tag, rows] : out.by_tag)
    std::stable_sort(rows.begin(), rows.end(),
                     [](const TruthRow& a, const TruthRow& b) { return a.time_s < b.time_s; });
  return out;
}

EstimatesFile read_estimates(const std::filesystem::path& path) {
  LineReader reader(path);
  Header header(reader, path, {"window_start_s", "tag_id", "x", "y", "z", "neighbors"});
  EstimatesFile out;
  for_each_row(reader, path, header, out.rejected, [&](const auto& f, std::size_t line, auto& log) {
    auto t = parse_finite(f[header[0]]);
    if (!t) return log.reject(line, RejectReason::BadTime, f[header[0]]);
    auto x = parse_finite(f[header[2]]);
    auto y = parse_finite(f[header[3]]);
    auto z = parse_finite(f[header[4]]);
    if (!x || !y || !z) return log.reject(line, RejectReason::BadValue, "x, y or z");
    Estimate e{*t, std::string(f[header[1]]), Vec3(*x, *y, *z), {}};
    if (!f[header[5]].empty())
      for (auto n : split(f[header[5]], ';')) e.neighbors.emplace_back(n);
    out.estimates.push_back(std::move(e));
  });
  return out;
}

void append_number(std::string& out, double v) {
  char buf[64];
  auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  std::string_view text(buf, static_cast<std::size_t>(end - buf));
  int digits = 0;
  bool leading = true;
  for (char c : text) {
    if (c == 'e' || c == 'E') break;
    if (c < '0' || c > '9') continue;
    if (leading && c == '0') continue;
    leading = false;
    ++digits;
  }
  if (digits >= 9)
    out += text;
  else
    fmt::format_to(std::back_inserter(out), "{:#.9g}", v);
}

std::string format_number(double v) {
  std::string out;
  append_number(out, v);
  return out;
}

std::string estimates_header() { return "window_start_s,tag_id,x,y,z,neighbors"; }

void append_estimate_row(std::string& out, const Estimate& e) {
  append_number(out, e.window_start_s);
  out += ',';
  out += e.tag_id;
  for (const double v : {e.position.x(), e.position.y(), e.position.z()}) {
    out += ',';
    append_number(out, v);
  }
  out += ',';
  for (std::size_t i = 0; i < e.neighbors.size(); ++i) {
    if (i > 0) out += ';';
    out += e.neighbors[i];
  }
}

std::string format_estimate_row(const Estimate& e) {
  std::string out;
  append_estimate_row(out, e);
  return out;
}

void write_estimates(const std::filesystem::path& path, const std::vector<Estimate>& estimates) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) throw std::runtime_error(fmt::format("{}: cannot write", path.string()));
  out << estimates_header() << '\n';
  for (const auto& e : estimates) out << format_estimate_row(e) << '\n';
  out.flush();
  if (!out) throw std::runtime_error(fmt::format("{}: write failed", path.string()));
}

}  // namespace landmarc
