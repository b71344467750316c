// CSV formats of CONTRACT sections 2-4, and every rejected input.
#include <gtest/gtest.h>

#include <charconv>
#include <fstream>
#include <random>
#include <sstream>

#include <fmt/format.h>
#include <spdlog/sinks/ostream_sink.h>
#include <spdlog/spdlog.h>

#include "landmarc/csv.hpp"
#include "landmarc/line_reader.hpp"
#include "landmarc/worker_pool.hpp"
#include "temp_dir.hpp"

namespace landmarc {
namespace {

using testing::TempDir;

Site two_reader_site() {
  return parse_site(R"({"readers":[{"id":"R1"},{"id":"R2"}],
    "reference_tags":[{"id":"A","position":{"x":0,"y":0}}],"tracking_tags":[{"id":"T"}]})",
                    "site.json");
}

TEST(Readings, ParsesRowsAndInternsTags) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  auto f = read_readings(dir.write("r.csv",
                                   "time_s,reader_id,tag_id,value\n"
                                   "0.5,R1,A,3\n"
                                   "1,R2,T,-4.25\r\n"
                                   "\n"
                                   "2, R1 , NEW ,7\n"),
                         site, tags);
  ASSERT_EQ(f.readings.size(), 3u);
  EXPECT_EQ(f.rejected.total(), 0u);
  EXPECT_EQ(f.readings[0].tag, 0u);  // reference tag A
  EXPECT_EQ(f.readings[1].tag, 1u);  // tracking tag T
  EXPECT_EQ(f.readings[1].reader, 1u);
  EXPECT_DOUBLE_EQ(f.readings[1].value, -4.25);
  EXPECT_EQ(tags.id(f.readings[2].tag), "NEW");
  EXPECT_FALSE(tags.is_reference(f.readings[2].tag));
}

TEST(Readings, AcceptsColumnsInAnyOrderAndByteOrderMark) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  auto f = read_readings(
      dir.write("r.csv", "\xEF\xBB\xBFvalue,tag_id,time_s,reader_id,extra\n5,A,1,R2,x\n"), site,
      tags);
  ASSERT_EQ(f.readings.size(), 1u);
  EXPECT_EQ(f.readings[0].reader, 1u);
  EXPECT_DOUBLE_EQ(f.readings[0].value, 5.0);
  EXPECT_DOUBLE_EQ(f.readings[0].time_s, 1.0);
}

TEST(Readings, SkipsAndCountsEachBadRowKind) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  auto f = read_readings(dir.write("r.csv",
                                   "time_s,reader_id,tag_id,value\n"
                                   "0,R1,A,3\n"
                                   "0,R9,A,3\n"     // unknown reader
                                   "0,R1,A,loud\n"  // non-numeric value
                                   "0,R1,A,nan\n"   // non-finite value
                                   "0,R1,A,inf\n"   // non-finite value
                                   "0,R1,A,3x\n"    // trailing garbage
                                   "noon,R1,A,3\n"  // non-numeric time
                                   "0,R1,A\n"       // missing field
                                   "0,R1,A,\n"      // empty field
                                   "0,R1,,3\n"      // empty tag id
                                   "1,R2,T,4\n"),
                         site, tags);
  EXPECT_EQ(f.readings.size(), 2u);
  EXPECT_EQ(f.rejected.of(RejectReason::UnknownReader), 1u);
  EXPECT_EQ(f.rejected.of(RejectReason::BadValue), 5u);
  EXPECT_EQ(f.rejected.of(RejectReason::BadTime), 1u);
  EXPECT_EQ(f.rejected.of(RejectReason::MissingField), 1u);
  EXPECT_EQ(f.rejected.of(RejectReason::EmptyId), 1u);
  EXPECT_EQ(f.rejected.total(), 9u);
  EXPECT_NE(f.rejected.summary().find("9 rows skipped"), std::string::npos);
}

TEST(Readings, MissingColumnIsAnErrorNamingIt) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  auto path = dir.write("r.csv", "time_s,reader_id,tag\n0,R1,A\n");
  try {
    read_readings(path, site, tags);
    FAIL();
  } catch (const CsvError& e) {
    std::string msg = e.what();
    EXPECT_NE(msg.find("missing column 'tag_id'"), std::string::npos) << msg;
    EXPECT_NE(msg.find("r.csv:1"), std::string::npos) << msg;
  }
}

TEST(Readings, EmptyFileIsAnError) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  EXPECT_THROW(read_readings(dir.write("e.csv", ""), site, tags), CsvError);
  EXPECT_THROW(read_readings(dir.write("b.csv", "\n\n"), site, tags), CsvError);
  EXPECT_THROW(read_readings(dir.path() / "absent.csv", site, tags), std::runtime_error);
}

TEST(Readings, HeaderOnlyFileHasNoReadings) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  auto f = read_readings(dir.write("h.csv", "time_s,reader_id,tag_id,value\n"), site, tags);
  EXPECT_TRUE(f.readings.empty());
  EXPECT_EQ(f.rejected.total(), 0u);
}

TEST(Readings, HugeLineIsSkippedWithoutBeingHeld) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  auto path = dir.path() / "huge.csv";
  {
    std::ofstream out(path, std::ios::binary);
    out << "time_s,reader_id,tag_id,value\n0,R1,A,1\n0,R1,";
    std::string chunk(1 << 20, 'X');
    for (int i = 0; i < 32; ++i) out << chunk;  // a 32 MiB tag id
    out << ",5\n1,R2,T,2\n";
  }
  auto f = read_readings(path, site, tags);
  EXPECT_EQ(f.readings.size(), 2u);  // the rows before and after survive
  EXPECT_EQ(f.rejected.of(RejectReason::LineTooLong), 1u);

  // The reader never buffers more than its limit of the long line.
  LineReader reader(path);
  std::string line;
  std::size_t peak = 0;
  int too_long = 0;
  for (auto s = reader.next(line); s != LineReader::Status::End; s = reader.next(line)) {
    peak = std::max(peak, line.capacity());
    too_long += s == LineReader::Status::TooLong;
  }
  EXPECT_EQ(too_long, 1);
  EXPECT_LE(peak, 2 * LineReader::kDefaultMaxLine);
  EXPECT_EQ(reader.line_number(), 4u);
}

TEST(Readings, ValuesOutsideThePhysicalRangeAreSkippedAndCounted) {
  TempDir dir;
  Site site = two_reader_site();  // RSSI: -150 ... +30 dBm
  TagTable tags(site);
  auto f = read_readings(dir.write("r.csv",
                                   "time_s,reader_id,tag_id,value\n"
                                   "0,R1,A,-150\n"    // the ends are inside
                                   "0,R1,A,30\n"      //
                                   "0,R1,A,1e308\n"   // finite but no radio says so
                                   "0,R1,A,-150.5\n"  //
                                   "0,R2,T,31\n"),
                         site, tags);
  EXPECT_EQ(f.readings.size(), 2u);
  EXPECT_EQ(f.rejected.of(RejectReason::OutOfRange), 3u);
  EXPECT_NE(f.rejected.summary().find("3 value out of range"), std::string::npos)
      << f.rejected.summary();

  Site power = parse_site(R"({"signal":"POWER_LEVEL","readers":[{"id":"R1"}],
    "reference_tags":[{"id":"A","position":{"x":0,"y":0}}]})",
                          "site.json");
  TagTable power_tags(power);
  auto g = read_readings(
      dir.write("p.csv", "time_s,reader_id,tag_id,value\n0,R1,A,1\n0,R1,A,8\n0,R1,A,0\n0,R1,A,9\n"),
      power, power_tags);
  EXPECT_EQ(g.readings.size(), 2u);
  EXPECT_EQ(g.rejected.of(RejectReason::OutOfRange), 2u);
}

TEST(Readings, LoggedIdsAreEscaped) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  std::ostringstream text;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(text);
  auto previous = spdlog::default_logger();
  spdlog::set_default_logger(std::make_shared<spdlog::logger>("csv-test", sink));
  auto f = read_readings(
      dir.write("r.csv", "time_s,reader_id,tag_id,value\n0,R\x1b[2J\r,A,3\n0,R1,A,3\n"), site,
      tags);
  spdlog::set_default_logger(previous);
  EXPECT_EQ(f.rejected.of(RejectReason::UnknownReader), 1u);
  const std::string log = text.str();
  EXPECT_EQ(log.find('\x1b'), std::string::npos) << log;
  EXPECT_NE(log.find("R\\x1b[2J"), std::string::npos) << log;
}

// Everything read_readings logs at warning level and above, one line per
// message, and (when asked) the debug lines too.
struct CapturedRead {
  ReadingsFile file;
  std::string warnings, debug;
};

CapturedRead read_capturing(const std::filesystem::path& path, const Site& site, TagTable& tags,
                            WorkerPool* pool, std::size_t min_part_bytes) {
  std::ostringstream text;
  auto sink = std::make_shared<spdlog::sinks::ostream_sink_mt>(text);
  sink->set_pattern("%l %v");
  auto previous = spdlog::default_logger();
  auto logger = std::make_shared<spdlog::logger>("csv-test", sink);
  logger->set_level(spdlog::level::debug);
  spdlog::set_default_logger(logger);
  CapturedRead out;
  try {
    out.file = pool ? read_readings(path, site, tags, pool, min_part_bytes)
                    : read_readings(path, site, tags);
  } catch (...) {
    spdlog::set_default_logger(previous);
    throw;
  }
  spdlog::set_default_logger(previous);
  std::istringstream lines(text.str());
  for (std::string line; std::getline(lines, line);)
    (line.starts_with("debug ") ? out.debug : out.warnings) += line + "\n";
  return out;
}

// A file with every kind of bad row scattered through it, tags the site does
// not list first seen at many places, blank lines, CR LF and LF mixed, a
// byte order mark and no line break after the last row.
std::string messy_readings(std::uint32_t seed, std::size_t rows) {
  std::mt19937 rng(seed);
  std::string text = "\xEF\xBB\xBFtime_s,reader_id,tag_id,value\r\n";
  const char* bad[] = {"0,R9,A,3", "0,R1,A,loud",  "noon,R1,A,3", "0,R1,A",
                       "0,R1,,3",  "0,R1,A,1e308", "0,R1,A,nan",  ""};
  for (std::size_t i = 0; i < rows; ++i) {
    const auto roll = rng() % 20;
    if (roll == 0) {
      text += bad[rng() % std::size(bad)];
    } else if (roll == 1) {
      text += std::string(LineReader::kDefaultMaxLine + rng() % 100, 'L');  // too long
    } else {
      const auto tag = rng() % 3 == 0 ? fmt::format("N{}", rng() % 60) : (rng() % 2 ? "A" : "T");
      text += fmt::format("{}.{},R{},{},-{}.{}", i / 10, rng() % 10, 1 + rng() % 2, tag,
                          40 + rng() % 50, rng() % 10);
    }
    text += rng() % 3 == 0 ? "\r\n" : "\n";
  }
  text += "9.5,R2,LAST,-60";  // no line break
  return text;
}

TEST(Readings, ReadInPartsEqualsOneReadFromStartToEnd) {
  TempDir dir;
  const Site site = two_reader_site();
  WorkerPool pool(3);
  for (const std::uint32_t seed : {1u, 2u, 3u}) {
    const auto path = dir.write(fmt::format("r{}.csv", seed), messy_readings(seed, 400));
    TagTable one_tags(site);
    const auto one = read_capturing(path, site, one_tags, nullptr, 0);
    ASSERT_GT(one.file.rejected.total(), 10u);
    ASSERT_GT(one_tags.size(), 20u);
    // Parts as small as can be, small, and about half the file.
    const std::size_t half = std::filesystem::file_size(path) / 3;
    for (const std::size_t part_bytes : {std::size_t{1}, std::size_t{700}, half}) {
      SCOPED_TRACE(::testing::Message() << "seed " << seed << ", parts of " << part_bytes << " B");
      TagTable tags(site);
      const auto parts = read_capturing(path, site, tags, &pool, part_bytes);
      // It was read in several parts (the file holds over a megabyte).
      EXPECT_NE(parts.debug.find("read in "), std::string::npos) << parts.debug;
      EXPECT_EQ(parts.debug.find("read in 1 parts"), std::string::npos) << parts.debug;
      ASSERT_EQ(parts.file.readings.size(), one.file.readings.size());
      for (std::size_t i = 0; i < one.file.readings.size(); ++i) {
        const auto &a = parts.file.readings[i], &b = one.file.readings[i];
        ASSERT_TRUE(a.time_s == b.time_s && a.reader == b.reader && a.tag == b.tag &&
                    a.value == b.value)
            << "row " << i;
      }
      EXPECT_EQ(parts.file.rejected.by_reason, one.file.rejected.by_reason);
      ASSERT_EQ(tags.size(), one_tags.size());
      for (std::uint32_t t = 0; t < tags.size(); ++t) EXPECT_EQ(tags.id(t), one_tags.id(t));
      // The same first rejects with the same file:line, and the same summary.
      EXPECT_EQ(parts.warnings, one.warnings);
    }
    EXPECT_EQ(one_tags.id(one.file.readings.back().tag), "LAST");
  }
}

// Found by fuzz_readings_csv: a reject in an early part, read in parts of
// 1 to 13 bytes.
TEST(Readings, ReadInTinyPartsAroundARejectEqualsOneRead) {
  TempDir dir;
  const Site site = two_reader_site();
  const std::string text =
      "time_s,reader_id,tag_id,value\n0,R1,A,-50\n0.5," + std::string(46, '\0') + "R2,T,-70\n";
  const auto path = dir.write("r.csv", text);
  WorkerPool pool(2);
  TagTable one_tags(site);
  const auto one = read_capturing(path, site, one_tags, nullptr, 0);
  ASSERT_EQ(one.file.readings.size(), 1u);
  for (std::size_t part_bytes = 1; part_bytes <= 13; ++part_bytes) {
    SCOPED_TRACE(::testing::Message() << "parts of " << part_bytes << " B");
    TagTable tags(site);
    const auto parts = read_capturing(path, site, tags, &pool, part_bytes);
    ASSERT_EQ(parts.file.readings.size(), one.file.readings.size());
    const auto &a = parts.file.readings[0], &b = one.file.readings[0];
    EXPECT_TRUE(a.time_s == b.time_s && a.reader == b.reader && a.tag == b.tag &&
                a.value == b.value);
    EXPECT_EQ(parts.file.rejected.by_reason, one.file.rejected.by_reason);
    EXPECT_EQ(tags.size(), one_tags.size());
  }
}

TEST(Readings, RejectsLoggedFromALaterPartNameTheirLine) {
  TempDir dir;
  const Site site = two_reader_site();
  std::string text = "time_s,reader_id,tag_id,value\n";
  for (int i = 0; i < 2000; ++i) text += "0,R1,A,-50\n";
  text += "0,R7,A,-50\r\n";  // line 2002
  for (int i = 0; i < 2000; ++i) text += "0,R2,T,-50\n";
  text += "0,R1,A,-500";  // line 4003, no line break
  const auto path = dir.write("r.csv", text);
  WorkerPool pool(2);
  TagTable tags(site);
  const auto got = read_capturing(path, site, tags, &pool, 1000);
  EXPECT_NE(got.debug.find("read in 4 parts"), std::string::npos) << got.debug;
  EXPECT_EQ(got.file.readings.size(), 4000u);
  EXPECT_NE(got.warnings.find("r.csv:2002: row skipped: unknown reader: R7"), std::string::npos)
      << got.warnings;
  EXPECT_NE(got.warnings.find("r.csv:4003: row skipped: value out of range: -500"),
            std::string::npos)
      << got.warnings;
  EXPECT_NE(got.warnings.find("2 rows skipped (1 unknown reader, 1 value out of range)"),
            std::string::npos)
      << got.warnings;
}

TEST(Readings, DirectoryIsNamedAsSuch) {
  TempDir dir;
  Site site = two_reader_site();
  TagTable tags(site);
  try {
    read_readings(dir.path(), site, tags);
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("is a directory"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find("empty file"), std::string::npos) << e.what();
  }
}

// Lines across the reader's buffer boundaries come back exactly as written:
// several MiB of lines of every length up to the limit, CR LF and LF mixed,
// the last line without a line break.
TEST(LineReaderTest, LinesAcrossBufferBoundariesAreExact) {
  TempDir dir;
  std::mt19937 rng(7);
  std::vector<std::string> lines;
  std::string text;
  std::size_t total = 0;
  while (total < 3 * LineReader::kChunk) {
    const std::size_t length = rng() % 5 == 0 ? rng() % LineReader::kDefaultMaxLine : rng() % 40;
    std::string line(length, 'a');
    for (auto& c : line) c = static_cast<char>('a' + rng() % 26);
    text += line;
    text += rng() % 2 ? "\r\n" : "\n";
    total += length + 2;
    lines.push_back(std::move(line));
  }
  lines.push_back("last");
  text += "last";
  auto path = dir.write("lines.txt", text);
  LineReader reader(path);
  std::string_view line;
  std::size_t i = 0;
  for (auto s = reader.next(line); s != LineReader::Status::End; s = reader.next(line), ++i) {
    ASSERT_EQ(s, LineReader::Status::Line);
    ASSERT_LT(i, lines.size());
    ASSERT_EQ(line, lines[i]) << "line " << i + 1;
  }
  EXPECT_EQ(i, lines.size());
  EXPECT_EQ(reader.line_number(), lines.size());
}

TEST(Truth, ParsesEmptyZAndSortsByTime) {
  TempDir dir;
  auto t = read_truth(dir.write("t.csv",
                                "time_s,tag_id,x,y,z\n"
                                "5,T,1,2,\n"
                                "1,T,3,4,1\n"
                                "0,U,1,1,0\n"
                                "x,U,1,1,0\n"));
  ASSERT_EQ(t.by_tag.size(), 2u);
  const auto& rows = t.by_tag.at("T");
  ASSERT_EQ(rows.size(), 2u);
  EXPECT_DOUBLE_EQ(rows[0].time_s, 1);
  EXPECT_DOUBLE_EQ(rows[1].position.z(), 0.0);
  EXPECT_EQ(t.rejected.of(RejectReason::BadTime), 1u);
}

TEST(Truth, ZColumnMayBeAbsent) {
  TempDir dir;
  auto t = read_truth(dir.write("t.csv", "time_s,tag_id,x,y\n0,T,1,2\n"));
  EXPECT_DOUBLE_EQ(t.by_tag.at("T")[0].position.y(), 2.0);
}

TEST(Estimates, RoundTripExactly) {
  TempDir dir;
  std::vector<Estimate> in = {{0.0, "T1", Vec3(0.1, 1.0 / 3.0, 0.0), {"A", "B"}},
                              {3600.5, "T2", Vec3(-2.5e-7, 12345.678901234, 1e-300), {}}};
  auto path = dir.path() / "e.csv";
  write_estimates(path, in);
  auto out = read_estimates(path);
  ASSERT_EQ(out.estimates.size(), 2u);
  for (std::size_t i = 0; i < in.size(); ++i) {
    EXPECT_EQ(out.estimates[i].window_start_s, in[i].window_start_s);
    EXPECT_EQ(out.estimates[i].tag_id, in[i].tag_id);
    EXPECT_EQ(out.estimates[i].position, in[i].position);  // bit-exact
    EXPECT_EQ(out.estimates[i].neighbors, in[i].neighbors);
  }
}

int significant_digits(const std::string& s) {
  int n = 0;
  bool leading = true;
  for (char c : s) {
    if (c == 'e') break;
    if (c < '0' || c > '9') continue;
    if (leading && c == '0') continue;
    leading = false;
    ++n;
  }
  return n;
}

TEST(Estimates, NumbersHaveAtLeastNineSignificantDigitsAndRoundTrip) {
  for (double v : {0.0, 1.0, 0.5, 1.0 / 3.0, 123456.789, -7.25, 1e-12, 3600.0}) {
    std::string s = format_number(v);
    if (v != 0.0) {
      EXPECT_GE(significant_digits(s), 9) << s;
    }
    double back = 0;
    std::from_chars(s.data(), s.data() + s.size(), back);
    EXPECT_EQ(back, v) << s;
  }
}

}  // namespace
}  // namespace landmarc
