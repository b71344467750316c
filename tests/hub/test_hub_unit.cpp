// The hub's pure parts: omlox times and fence bodies, bearer tokens, request
// targets and WebSocket subscription filters.

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "landmarc/hub_service/access.hpp"
#include "landmarc/hub_service/api.hpp"
#include "landmarc/hub_service/omlox.hpp"
#include "landmarc/hub_service/server.hpp"

namespace landmarc::hub {
namespace {

using nlohmann::json;

TEST(OmloxTime, FormatsAndParsesRfc3339AndUnixSeconds) {
  const std::int64_t ns = 1'781'496'378'123'456'000;
  EXPECT_EQ(format_time(ns), "2026-06-15T04:06:18.123456Z");
  EXPECT_EQ(parse_time(format_time(ns)), ns);
  EXPECT_EQ(parse_time("2026-06-15T06:06:18.123456+02:00"), ns);
  EXPECT_EQ(parse_time("1781496378.5"), 1'781'496'378'500'000'000);
  for (const char* bad : {"", "soon", "2026-13-01T00:00:00Z", "2026-06-15T04:19:38", "nan", "inf",
                          "2026-06-15T04:19:38Zjunk"})
    EXPECT_FALSE(parse_time(bad).has_value()) << bad;
}

TEST(OmloxFence, ReadsPolygonsAndCirclesAndNamesTheBadField) {
  Zone z;
  ASSERT_EQ(parse_fence(json::parse(R"({"id": "a", "region": {"type": "Polygon",
      "coordinates": [[[0,0],[2,0],[2,2],[0,0]]]}, "exit_tolerance": 0.5, "exit_delay": 1500,
      "properties": {"min_dwell": 2000, "z_max": 3}})"),
                        z),
            "");
  EXPECT_EQ(z.polygon.size(), 3u);  // the closing point is dropped
  EXPECT_DOUBLE_EQ(z.tolerance_m, 0.5);
  EXPECT_DOUBLE_EQ(z.exit_delay_s, 1.5);
  EXPECT_DOUBLE_EQ(z.min_dwell_s, 2.0);
  EXPECT_EQ(z.z_max, 3.0);
  // What goes out reads back the same.
  Zone back;
  ASSERT_EQ(parse_fence(fence_json(z), back), "");
  EXPECT_EQ(fence_json(back), fence_json(z));

  Zone c;
  ASSERT_EQ(parse_fence(json::parse(R"({"region": {"type": "Point", "coordinates": [1, 2]},
      "radius": 3})"),
                        c),
            "");
  EXPECT_EQ(c.shape, Zone::Shape::Circle);
  EXPECT_DOUBLE_EQ(c.radius_m, 3);

  const std::pair<const char*, const char*> bad[] = {
      {R"([])", "body"},
      {R"({"id": 5, "region": {}})", "id"},
      {R"({"id": "a"})", "region"},
      {R"({"region": {"type": "Line", "coordinates": []}})", "region.type"},
      {R"({"region": {"type": "Polygon", "coordinates": [[[0,0],[1,"x"],[1,1]]]}})",
       "region.coordinates[0][1][1]"},
      {R"({"region": {"type": "Polygon", "coordinates": [[[0,0],[1,0],[1,1]], [[0,0]]]}})",
       "holes"},
      {R"({"region": {"type": "Point", "coordinates": [1, 2]}})", "radius"},
      {R"({"crs": "EPSG:4326", "region": {"type": "Point", "coordinates": [1, 2]}})", "crs"},
      {R"({"region": {"type": "Point", "coordinates": [1, 2]}, "radius": 1, "floor": 1.5})",
       "floor"},
  };
  for (const auto& [body, field] : bad) {
    Zone zone;
    const auto why = parse_fence(json::parse(body), zone);
    EXPECT_NE(why.find(field), std::string::npos) << body << " -> " << why;
  }
}

TEST(BearerTokens, GrantsByFileAndRefusesEverythingElse) {
  const auto dir = std::filesystem::temp_directory_path() / "landmarc-hub-tokens";
  std::filesystem::create_directories(dir);
  std::ofstream(dir / "rw") << "# comment\n\nwrite-token-0123456789\n";
  std::ofstream(dir / "ro") << "read-token-0123456789\n";
  std::ofstream(dir / "short") << "tooshort\n";
  BearerTokens t;
  t.load((dir / "rw").string(), Grant::Write);
  t.load((dir / "ro").string(), Grant::Read);
  EXPECT_EQ(t.size(), 2u);
  EXPECT_EQ(t.check("Bearer write-token-0123456789"), Grant::Write);
  EXPECT_EQ(t.check("bearer read-token-0123456789"), Grant::Read);
  EXPECT_EQ(t.check("Bearer read-token-012345678"), Grant::None);
  EXPECT_EQ(t.check("Basic write-token-0123456789"), Grant::None);
  EXPECT_EQ(t.check(""), Grant::None);
  BearerTokens bad;
  try {
    bad.load((dir / "short").string(), Grant::Write);
    FAIL() << "a short token was accepted";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("short:1"), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find("tooshort"), std::string::npos) << e.what();
  }
  std::filesystem::remove_all(dir);
}

TEST(RequestTarget, SplitsAndDecodesPathAndQuery) {
  std::string path;
  std::map<std::string, std::string> q;
  ASSERT_TRUE(
      split_target("/v2/trackables/tag%201/locations?from=1&to=2026-01-01T00%3A00%3A00Z", path, q));
  EXPECT_EQ(path, "/v2/trackables/tag 1/locations");
  EXPECT_EQ(q.at("from"), "1");
  EXPECT_EQ(q.at("to"), "2026-01-01T00:00:00Z");
  EXPECT_FALSE(split_target("/v2/%zz", path, q));
  EXPECT_FALSE(split_target("/v2/%2", path, q));
}

TEST(Subscriptions, ParamsSelectByFieldAndTrackable) {
  const json loc = {{"provider_id", "t1"}, {"trackables", {"t1"}}};
  EXPECT_TRUE(params_match(json::object(), loc));
  EXPECT_TRUE(params_match({{"provider_id", "t1"}, {"token", "x"}}, loc));
  EXPECT_FALSE(params_match({{"provider_id", "t2"}}, loc));
  EXPECT_TRUE(params_match({{"trackable_id", "t1"}}, loc));
  EXPECT_FALSE(params_match({{"trackable_id", "t2"}}, loc));
  EXPECT_FALSE(params_match({{"fence_id", "z"}}, loc));
}

}  // namespace
}  // namespace landmarc::hub
