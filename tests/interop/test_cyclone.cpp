// Any DDS client can subscribe: a Cyclone DDS subscriber, built from our
// IDL with Cyclone's own code generator, receives landmarc/locations from the
// Fast DDS services and decodes the same estimates `landmarc locate` computes.

#include <fmt/format.h>
#include <gtest/gtest.h>

#include <cmath>
#include <fstream>
#include <sstream>

#include "pipeline_support.hpp"

namespace landmarc::test {
namespace {

// Runs the pipeline with one algorithm and checks what Cyclone decoded against
// `landmarc locate` with the same algorithm; `with_error` says whether the
// algorithm estimates its error (LocationEstimate.error_m > 0) or not (< 0).
void expect_cyclone_decodes(const std::string& algorithm, bool with_error) {
  const auto dir = scratch_dir("cyclone-" + algorithm);
  const std::string domain = std::to_string(own_domain());
  const std::string site = LANDMARC_FIXTURES "/small-power.json";
  const std::string readings = LANDMARC_FIXTURES "/small-power-readings.csv";
  ASSERT_EQ(run(LANDMARC_CLI,
                {"locate", "--site", site, "--readings", readings, "--window", "15", "--algorithm",
                 algorithm, "--out", (dir / "offline.csv").string()},
                dir / "locate.log"),
            0);
  const auto offline = read_estimates(dir / "offline.csv").estimates;
  ASSERT_FALSE(offline.empty());
  auto common = [&](const std::string& id, std::vector<std::string> extra) {
    std::vector<std::string> a{"--site", site, "--domain",       domain,
                               "--id",   id,   "--qos-profiles", LANDMARC_QOS_FILE};
    a.insert(a.end(), extra.begin(), extra.end());
    return a;
  };
  // UDP between the two implementations: Fast DDS shared memory is its own.
  Process subscriber(LANDMARC_CYCLONE_SUBSCRIBER, {domain, std::to_string(offline.size()), "60"},
                     dir / "cyclone.out");
  Process aggregator(service("landmarc-aggregator"), common("agg", {"--window", "15"}),
                     dir / "agg.log");
  Process locator(service("landmarc-locator"),
                  common("fast-dds-locator", {"--algorithm", algorithm}), dir / "loc.log");
  std::this_thread::sleep_for(std::chrono::seconds(2));  // discovery across implementations
  Process gateway(service("landmarc-gateway"),
                  common("gw", {"--source", "replay", "--readings", readings, "--speed", "max"}),
                  dir / "gw.log");
  ASSERT_EQ(gateway.wait(std::chrono::seconds(60)), std::optional<int>(0)) << gateway.log();
  ASSERT_EQ(subscriber.wait(std::chrono::seconds(70)), std::optional<int>(0))
      << subscriber.log() << locator.log();

  // tag_id,x,y,z,stamp_ns,neighbours,locator_id,algorithm,error_m -> estimates CSV.
  std::istringstream out(subscriber.log());
  std::ofstream csv(dir / "cyclone.csv");
  csv << "window_start_s,tag_id,x,y,z,neighbors\n";
  std::string line;
  std::size_t decoded = 0;
  while (std::getline(out, line)) {
    std::vector<std::string> f;
    std::stringstream ss(line);
    for (std::string field; std::getline(ss, field, ',');) f.push_back(field);
    if (f.size() != 9) continue;  // Cyclone's own log lines
    EXPECT_EQ(f[6], "fast-dds-locator");
    EXPECT_EQ(f[7], algorithm);
    const double error_m = std::stod(f[8]);
    if (with_error) {
      EXPECT_TRUE(std::isfinite(error_m) && error_m > 0 && error_m < 100) << line;
    } else {
      EXPECT_EQ(error_m, -1.0) << line;
    }
    csv << fmt::format("{},{},{},{},{},{}\n", std::stod(f[4]) / 1e9, f[0], f[1], f[2], f[3], f[5]);
    ++decoded;
  }
  csv.close();
  EXPECT_EQ(decoded, offline.size());
  expect_same_estimates(dir / "offline.csv", dir / "cyclone.csv");
}

TEST(CycloneInterop, CycloneSubscriberDecodesLocations) {
  expect_cyclone_decodes("landmarc", false);  // exact LANDMARC has no error estimate
}

TEST(CycloneInterop, CycloneSubscriberDecodesTheErrorEstimate) {
  expect_cyclone_decodes("vire", true);
}

// The location hub's landmarc/fence_events, read by Cyclone DDS: a tag walks
// into a zone and out again, and the Cyclone subscriber decodes one entry
// and one exit with the positions that decided them.
TEST(CycloneInterop, CycloneSubscriberDecodesFenceEvents) {
  const auto dir = scratch_dir("cyclone-fences");
  const std::string domain = std::to_string(own_domain());
  {
    std::ofstream site(dir / "site.json");
    site << R"({"name": "fences", "readers": [{"id": "r1"}],
      "reference_tags": [{"id": "ref", "position": {"x": 0, "y": 0, "z": 0}}],
      "zones": [{"id": "room", "tolerance_m": 0.2, "polygon":
        [{"x": 0, "y": 0}, {"x": 4, "y": 0}, {"x": 4, "y": 4}, {"x": 0, "y": 4}]}]})";
    std::ofstream fixes(dir / "fixes.csv");
    for (int i = 0; i <= 16; ++i)
      fixes << fmt::format("walker,{},2,0,{}\n", -2 + 0.5 * i, 1000 + i);
  }
  Process subscriber(LANDMARC_CYCLONE_SUBSCRIBER, {domain, "2", "60", "fence_events"},
                     dir / "cyclone.out");
  Process hub(service("landmarc-hub"),
              {"--site", (dir / "site.json").string(), "--domain", domain, "--id", "hub-1",
               "--qos-profiles", LANDMARC_QOS_FILE, "--db", (dir / "hub.sqlite").string(),
               "--http-port", "0"},
              dir / "hub.log");
  ASSERT_EQ(run(LANDMARC_HUB_FIX_PUBLISHER, {domain, (dir / "fixes.csv").string()},
                dir / "publisher.log"),
            0)
      << hub.log();
  ASSERT_EQ(subscriber.wait(std::chrono::seconds(70)), std::optional<int>(0))
      << subscriber.log() << hub.log();
  std::vector<std::string> lines;
  std::istringstream out(subscriber.log());
  for (std::string line; std::getline(out, line);)
    if (line.rfind("room,", 0) == 0) lines.push_back(line);
  ASSERT_EQ(lines.size(), 2u) << subscriber.log();
  // zone,tag,event_type,x,y,z,stamp_ns,hub: inside by more than 0.2 m at
  // x = 0.5, outside by more than 0.2 m at x = 4.5.
  EXPECT_EQ(lines[0].substr(0, lines[0].find(",2,")), "room,walker,region_entry,0.5");
  EXPECT_EQ(lines[1].substr(0, lines[1].find(",2,")), "room,walker,region_exit,4.5");
  EXPECT_NE(lines[0].find(",hub-1"), std::string::npos) << lines[0];
}

}  // namespace
}  // namespace landmarc::test
