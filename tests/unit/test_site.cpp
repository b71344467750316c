// Site loading and every rejection of CONTRACT section 1.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include <fmt/format.h>

#include "landmarc/site.hpp"

namespace landmarc {
namespace {

constexpr const char* kMinimal = R"({
  "name": "lab",
  "signal": "POWER_LEVEL",
  "readers": [{"id": "R1", "position": {"x": 0, "y": 0}}, {"id": "R2"}],
  "reference_tags": [{"id": "A", "position": {"x": 1, "y": 1, "z": 0}},
                     {"id": "B", "position": {"x": 2, "y": 1}}],
  "tracking_tags": [{"id": "T1", "position": {"x": 1.5, "y": 2.1}}, {"id": "T2"}],
  "locator": {"k": 3}
})";

// Expects parse_site to throw a SiteError whose message contains `needle`.
void expect_rejected(const std::string& json, const std::string& needle) {
  try {
    parse_site(json, "site.json");
    FAIL() << "accepted: " << json;
  } catch (const SiteError& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos)
        << "message '" << e.what() << "' lacks '" << needle << "'";
    EXPECT_NE(std::string(e.what()).find("site.json"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos) << "not one line";
  }
}

std::string replace(std::string s, const std::string& from, const std::string& to) {
  auto pos = s.find(from);
  EXPECT_NE(pos, std::string::npos) << from;
  return s.replace(pos, from.size(), to);
}

TEST(Site, LoadsMinimalSite) {
  Site s = parse_site(kMinimal, "site.json");
  EXPECT_EQ(s.name, "lab");
  EXPECT_EQ(s.signal, SignalKind::PowerLevel);
  ASSERT_EQ(s.readers.size(), 2u);
  EXPECT_TRUE(s.readers[0].position.has_value());
  EXPECT_FALSE(s.readers[1].position.has_value());
  ASSERT_EQ(s.reference_tags.size(), 2u);
  EXPECT_DOUBLE_EQ(s.reference_tags[1].position->x(), 2.0);
  EXPECT_DOUBLE_EQ(s.reference_tags[1].position->z(), 0.0);
  EXPECT_TRUE(s.tracking_tags[0].position.has_value());
  EXPECT_FALSE(s.tracking_tags[1].position.has_value());
  EXPECT_EQ(s.k, 3);
  EXPECT_EQ(s.missing_value, 9.0);  // POWER_LEVEL default
  EXPECT_EQ(s.reader_index("R2"), 1u);
  EXPECT_EQ(s.reference_index("B"), 1u);
  EXPECT_EQ(s.tracking_index("T2"), 1u);
  EXPECT_FALSE(s.reader_index("nope"));
}

TEST(Site, DefaultsForRssi) {
  Site s = parse_site(R"({"readers":[{"id":"R"}],"reference_tags":[]})", "x");
  EXPECT_EQ(s.signal, SignalKind::RssiDbm);
  EXPECT_EQ(s.missing_value, -110.0);
  EXPECT_EQ(s.k, 4);
}

TEST(Site, AcceptsLowerCamelCaseKeys) {
  Site s = parse_site(
      R"({"readers":[{"id":"R"}],"referenceTags":[{"id":"A","position":{"x":1,"y":2}}],
          "trackingTags":[{"id":"T"}],"locator":{"missingValue":-95}})",
      "x");
  EXPECT_EQ(s.reference_tags.size(), 1u);
  EXPECT_EQ(s.tracking_tags.size(), 1u);
  EXPECT_EQ(s.missing_value, -95.0);
}

TEST(Site, RejectsDuplicateIds) {
  expect_rejected(replace(kMinimal, R"("id": "B")", R"("id": "A")"), "duplicate id 'A'");
  expect_rejected(replace(kMinimal, R"("id": "T2")", R"("id": "A")"), "tracking_tags[1].id");
  expect_rejected(replace(kMinimal, R"({"id": "R2"})", R"({"id": "R1"})"), "readers[1].id");
}

TEST(Site, RejectsReferenceTagWithoutPosition) {
  expect_rejected(
      replace(kMinimal, R"({"id": "B", "position": {"x": 2, "y": 1}})", R"({"id": "B"})"),
      "reference_tags[1].position");
}

TEST(Site, RejectsNaNAndInfinity) {
  expect_rejected(replace(kMinimal, R"("x": 2, "y": 1)", R"("x": "NaN", "y": 1)"),
                  "reference_tags[1].position.x");
  expect_rejected(replace(kMinimal, R"("x": 1.5, "y": 2.1)", R"("x": 1.5, "y": "Infinity")"),
                  "tracking_tags[0].position.y");
  expect_rejected(replace(kMinimal, R"("k": 3)", R"("k": 3, "missing_value": "-Infinity")"),
                  "locator.missing_value");
}

TEST(Site, RejectsUnknownKeyNamingIt) {
  expect_rejected(replace(kMinimal, R"("name": "lab")", R"("name": "lab", "colour": "red")"),
                  "colour");
  expect_rejected(replace(kMinimal, R"("x": 2, "y": 1)", R"("x": 2, "y": 1, "w": 3)"), "w");
}

TEST(Site, RejectsBadK) {
  expect_rejected(replace(kMinimal, R"("k": 3)", R"("k": 0)"), "locator.k");
  expect_rejected(replace(kMinimal, R"("k": 3)", R"("k": -2)"), "locator.k");
  expect_rejected(replace(kMinimal, R"("k": 3)", R"("k": 33)"), "locator.k");
}

TEST(Site, RejectsMalformedJsonAndWrongTypes) {
  expect_rejected(R"({"readers": [)", "site.json");
  expect_rejected(replace(kMinimal, R"("name": "lab")", R"("name": 5)"), "name");
  expect_rejected(replace(kMinimal, R"("POWER_LEVEL")", R"("DECIBELS")"), "signal");
}

TEST(Site, RejectsSiteWithoutReaders) { expect_rejected(R"({"reference_tags": []})", "readers"); }

TEST(Site, RejectsIdsThatBreakCsv) {
  expect_rejected(replace(kMinimal, R"("id": "T2")", R"("id": "T,2")"), "tracking_tags[1].id");
  expect_rejected(replace(kMinimal, R"("id": "T2")", R"("id": "")"), "tracking_tags[1].id");
}

TEST(Site, RejectsDuplicateKeysNamingThePath) {
  expect_rejected(replace(kMinimal, R"("name": "lab",)", R"("name": "lab", "name": "other",)"),
                  "name: duplicate key");
  expect_rejected(replace(kMinimal, R"({"x": 1, "y": 1, "z": 0})", R"({"x": 1, "y": 1, "x": 5})"),
                  "reference_tags[0].position.x: duplicate key");
  // Both spellings of one field are the same key.
  expect_rejected(
      replace(kMinimal, R"("locator": {"k": 3})", R"("locator": {"k": 3}, "trackingTags": [])"),
      "tracking_tags: duplicate key");
  // The same key in different objects is fine.
  EXPECT_NO_THROW(parse_site(kMinimal, "site.json"));
}

TEST(Site, RejectsIdsWithControlCharactersOrOnlySpaces) {
  expect_rejected(replace(kMinimal, R"("id": "R2")", R"("id": "R\u00002")"),
                  "readers[1].id: id 'R\\x002' contains a control character");
  expect_rejected(replace(kMinimal, R"("id": "T2")", R"("id": "T\u001b[2J")"),
                  "tracking_tags[1].id");
  expect_rejected(replace(kMinimal, R"("id": "A")", R"("id": "   ")"),
                  "reference_tags[0].id: id must not be only spaces");
  expect_rejected(replace(kMinimal, R"("id": "A")", R"("id": "\t")"), "reference_tags[0].id");
  EXPECT_NO_THROW(parse_site(replace(kMinimal, R"("id": "A")", R"("id": "tag A")"), "s.json"));
}

TEST(Site, RejectsUnknownEnumNumbers) {
  expect_rejected(replace(kMinimal, R"("signal": "POWER_LEVEL")", R"("signal": 7)"),
                  "signal: unknown signal 7");
  EXPECT_EQ(
      parse_site(replace(kMinimal, R"("signal": "POWER_LEVEL")", R"("signal": 1)"), "s").signal,
      SignalKind::PowerLevel);
  expect_rejected(replace(kMinimal, R"("locator": {"k": 3})",
                          R"("locator": {"k": 3}, "simulation": {"profile": 9})"),
                  "simulation.profile: unknown profile 9");
}

TEST(Site, RejectsNonPositiveDurationsWhenLoaded) {
  for (const char* field : {"range_dwell_s", "beacon_interval_s", "capacity_window_s",
                            "truth_interval_s", "blockage_duration_s"})
    for (const char* value : {"0", "-30"}) {
      const std::string section = fmt::format(R"("simulation": {{"{}": {}}})", field, value);
      expect_rejected(replace(kMinimal, R"("locator": {"k": 3})",
                              std::string(R"("locator": {"k": 3}, )") + section),
                      std::string("simulation.") + field);
    }
}

TEST(Site, MissingFileIsSiteError) {
  try {
    load_site("/nonexistent/site.json");
    FAIL() << "no error";
  } catch (const SiteError& e) {
    EXPECT_NE(std::string(e.what()).find("No such file or directory"), std::string::npos)
        << e.what();
  }
}

// What a container sees when the host's site file was missing at bind-mount time.
TEST(Site, DirectoryIsNamedAsSuch) {
  const auto dir = std::filesystem::temp_directory_path() / "landmarc-site-dir-test";
  std::filesystem::create_directories(dir);
  try {
    load_site(dir);
    FAIL() << "no error";
  } catch (const SiteError& e) {
    EXPECT_NE(std::string(e.what()).find("is a directory"), std::string::npos) << e.what();
  }
  std::filesystem::remove(dir);
}

// Tag lists of plain elements are read by a scanner of their own and the rest
// of the file by protobuf; one element that is not plain (here an extra
// "speed_mps": 0, which means nothing new) leaves its whole list to protobuf.
// Both readings must give the same site, bit for bit, whatever the spelling
// of the numbers, the order of the keys or the whitespace.
TEST(Site, PlainTagListsReadAsProtobufReadsThem) {
  const char* numbers[] = {"0",
                           "-0",
                           "7",
                           "-12",
                           "3.25",
                           "1e2",
                           "1E+2",
                           "-2.5e-3",
                           "0.1",
                           "123456789012345678901234567890",
                           "1e-320",
                           "4.9e-324",
                           "0.30000000000000004",
                           "-1.7976931348623157e308",
                           "-0.0",
                           "-0e0",
                           "18446744073709551617"};
  std::size_t next = 0;
  auto number = [&] { return numbers[next++ % std::size(numbers)]; };
  auto list = [&](const char* prefix, int count, bool all_positioned, bool spoil) {
    std::string out = "[";
    for (int i = 0; i < count; ++i) {
      if (i) out += i % 3 ? ", " : ",\n\t ";
      std::string pos;
      const int axes = i % 8;  // which of x, y, z are given
      for (int a = 0; a < 3; ++a)
        if (axes & (1 << a))
          pos += fmt::format("{}\"{}\" :{}", pos.empty() ? "" : ", ", "xyz"[a], number());
      const bool positioned = all_positioned || i % 5 != 0;
      const std::string id = fmt::format("\"id\": \"{}-{} ~!#{}\"", prefix, i, i % 7);
      const std::string position = positioned ? fmt::format("\"position\": {{{}}}", pos) : "";
      std::string element = i % 2 || position.empty()
                                ? id + (position.empty() ? "" : ", " + position)
                                : position + ",\r\n" + id;
      if (spoil && i == count - 1) element += ", \"speed_mps\": 0";
      out += "{" + element + "}";
    }
    return out + "]";
  };
  for (const bool camel : {false, true}) {
    auto site = [&](bool spoil) {
      next = 0;
      return fmt::format(
          R"({{"name": "plain", "readers": [{{"id": "R1"}}], "{}": {}, "locator": {{"k": 2}},
              "{}": {}}})",
          camel ? "referenceTags" : "reference_tags", list("ref", 300, true, spoil),
          camel ? "trackingTags" : "tracking_tags", list("tag", 200, false, spoil));
    };
    const Site fast = parse_site(site(false), "plain.json");
    const Site slow = parse_site(site(true), "plain.json");
    auto same = [](const std::vector<TagInfo>& a, const std::vector<TagInfo>& b) {
      ASSERT_EQ(a.size(), b.size());
      for (std::size_t i = 0; i < a.size(); ++i) {
        ASSERT_EQ(a[i].id, b[i].id);
        ASSERT_EQ(a[i].position.has_value(), b[i].position.has_value()) << a[i].id;
        if (!a[i].position) continue;
        for (int axis = 0; axis < 3; ++axis) {
          const double x = (*a[i].position)[axis], y = (*b[i].position)[axis];
          ASSERT_EQ(x, y) << a[i].id << " axis " << axis;
          ASSERT_EQ(std::signbit(x), std::signbit(y)) << a[i].id << " axis " << axis;
        }
        ASSERT_TRUE(a[i].path.empty());
        ASSERT_EQ(a[i].speed_mps, b[i].speed_mps);
      }
    };
    same(fast.reference_tags, slow.reference_tags);
    same(fast.tracking_tags, slow.tracking_tags);
    EXPECT_EQ(fast.reference_index("ref-299 ~!#5"), 299u);
    EXPECT_EQ(fast.tracking_index("tag-0 ~!#0"), 0u);
    EXPECT_EQ(fast.k, 2);
  }
}

// A plain list's errors name the element as protobuf's reading would, and a
// fault outside the lists is reported at its byte in the whole file.
TEST(Site, PlainTagListErrorsNameTheElement) {
  const std::string base = R"({"readers": [{"id": "R1"}],
    "reference_tags": [{"id": "A", "position": {"x": 1}}, {"id": "B", "position": {"y": 2}}],
    "tracking_tags": [{"id": "T"}, {"id": "U", "position": {"z": 3}}]})";
  expect_rejected(replace(base, R"("id": "U")", R"("id": "A")"),
                  "tracking_tags[1].id: duplicate id 'A' (first used at reference_tags[0].id)");
  expect_rejected(replace(base, R"({"id": "B", "position": {"y": 2}})", R"({"id": "B"})"),
                  "reference_tags[1].position: reference tag 'B' has no position");
  expect_rejected(replace(base, R"("id": "T")", R"("id": "")"), "tracking_tags[0].id");
  expect_rejected(replace(base, R"("id": "T")", R"("id": "T", "id": "V")"),
                  "tracking_tags[0].id: duplicate key");
  expect_rejected(replace(base, R"({"x": 1})", R"({"x": 1, "x": 2})"),
                  "reference_tags[0].position.x: duplicate key");
  expect_rejected(replace(base, R"({"z": 3})", R"({"z": 1e400})"), "exceeds the range of double");
  expect_rejected(replace(base, R"({"z": 3})", R"({"z": 01})"), "Octal/hex numbers");
  // A trailing comma after the lists: the byte counts in the whole file.
  const std::string trailing = base.substr(0, base.size() - 1) + ",}";
  expect_rejected(trailing, fmt::format("not valid JSON at byte {}", trailing.size()));
}

TEST(Site, ExpandsReferenceGridAndTrackingGenerator) {
  Site s = parse_site(R"({
    "readers": [{"id": "R"}],
    "reference_grid": {"id_prefix": "G", "origin": {"x": 1, "y": 2}, "spacing": {"x": 0.5, "y": 2},
                       "count_x": 3, "count_y": 4},
    "tracking_generator": {"id_prefix": "T", "count": 12, "min": {"x": 0, "y": 0},
                           "max": {"x": 10, "y": 5}, "seed": 7}
  })",
                      "grid.json");
  ASSERT_EQ(s.reference_tags.size(), 12u);
  EXPECT_EQ(s.reference_tags[0].id, "G00");
  EXPECT_EQ(s.reference_tags[11].id, "G11");
  EXPECT_DOUBLE_EQ(s.reference_tags[4].position->x(), 1.5);  // x fastest
  EXPECT_DOUBLE_EQ(s.reference_tags[4].position->y(), 4.0);
  ASSERT_EQ(s.tracking_tags.size(), 12u);
  for (const auto& t : s.tracking_tags) {
    ASSERT_TRUE(t.position);
    EXPECT_GE(t.position->x(), 0);
    EXPECT_LE(t.position->x(), 10);
    EXPECT_GE(t.position->y(), 0);
    EXPECT_LE(t.position->y(), 5);
  }
  // Same seed, same tags; another seed, other positions.
  Site again = parse_site(R"({"readers":[{"id":"R"}],"tracking_generator":{"id_prefix":"T",
      "count":12,"min":{"x":0,"y":0},"max":{"x":10,"y":5},"seed":7}})",
                          "g");
  Site other = parse_site(R"({"readers":[{"id":"R"}],"tracking_generator":{"id_prefix":"T",
      "count":12,"min":{"x":0,"y":0},"max":{"x":10,"y":5},"seed":8}})",
                          "g");
  EXPECT_EQ(*again.tracking_tags[5].position, *s.tracking_tags[5].position);
  EXPECT_NE(*other.tracking_tags[5].position, *s.tracking_tags[5].position);
}

}  // namespace
}  // namespace landmarc
