// The radio simulator: determinism, the physics of each model part, scan
// decoding, moving tags' truth, and rejection of bad parameters.
#include <fmt/format.h>
#include <gtest/gtest.h>

#include <sys/wait.h>
#include <unistd.h>
#include <algorithm>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <map>
#include <numeric>
#include <set>
#include <sstream>

#include "landmarc/simulator.hpp"

namespace landmarc {
namespace {

// One reader at the origin and static tags at the given positions; the
// `simulation` section is spliced in verbatim.
std::string site_json(const std::string& signal, const std::vector<Vec3>& tags,
                      const std::string& simulation, bool tracking = true) {
  std::string list;
  for (std::size_t i = 0; i < tags.size(); ++i)
    list += fmt::format(R"({}{{"id":"T{}","position":{{"x":{},"y":{},"z":{}}}}})", i ? "," : "", i,
                        tags[i].x(), tags[i].y(), tags[i].z());
  return fmt::format(
      R"({{"name":"test","signal":"{}","readers":[{{"id":"R","position":{{"x":0,"y":0}}}}],)"
      R"("{}":[{}],"simulation":{{{}}}}})",
      signal, tracking ? "tracking_tags" : "reference_tags", list, simulation);
}

// Everything random switched off except what a test turns back on: the
// defaults below, overridden key by key by `changes`.
std::string quiet(const std::map<std::string, std::string>& changes = {}) {
  std::map<std::string, std::string> keys{
      {"shadowing_sigma_db", "0"},
      {"multipath_components", "0"},
      {"tag_power_sigma_db", "0"},
      {"beacon_loss_probability", "0"},
      {"sensitivity_dbm", "-200"},
      {"rssi_step_db", "0.001"},
      {"day", R"({"blockage_rate_per_hour":0,"fading_sigma_db":0})"},
      {"night", R"({"blockage_rate_per_hour":0,"fading_sigma_db":0})"}};
  for (const auto& [k, v] : changes) keys[k] = v;
  std::string out;
  for (const auto& [k, v] : keys) out += (out.empty() ? "\"" : ",\"") + k + "\":" + v;
  return out;
}

std::vector<Reading> run(const Site& site, std::uint64_t seed, double duration) {
  Simulator sim(site, seed);
  std::vector<Reading> out;
  sim.advance(duration, out);
  return out;
}

// Mean value per tag (TagTable index).
std::map<std::uint32_t, double> mean_by_tag(const std::vector<Reading>& readings) {
  std::map<std::uint32_t, std::pair<double, int>> acc;
  for (const auto& r : readings) {
    acc[r.tag].first += r.value;
    acc[r.tag].second += 1;
  }
  std::map<std::uint32_t, double> out;
  for (const auto& [tag, a] : acc) out[tag] = a.first / a.second;
  return out;
}

bool same(const std::vector<Reading>& a, const std::vector<Reading>& b) {
  if (a.size() != b.size()) return false;
  for (std::size_t i = 0; i < a.size(); ++i)
    if (a[i].time_s != b[i].time_s || a[i].reader != b[i].reader || a[i].tag != b[i].tag ||
        a[i].value != b[i].value)
      return false;
  return true;
}

Site paper_site(const std::string& name) {
  return load_site(std::string(LANDMARC_SITES_DIR) + "/" + name + ".json");
}

TEST(Simulator, SameSeedSameReadingsWhateverTheChunking) {
  const Site site = paper_site("paper-standard");
  const auto once = run(site, 7, 4 * 3600.0);
  ASSERT_GT(once.size(), 1000u);
  Simulator sim(site, 7);
  std::vector<Reading> pieces;
  for (double t = 0; t < 4 * 3600.0;) {
    t = std::min(4 * 3600.0, t + 17.3);  // not a multiple of anything in the model
    sim.advance(t, pieces);
  }
  EXPECT_TRUE(same(once, pieces));
  EXPECT_FALSE(same(once, run(site, 8, 4 * 3600.0)));
  EXPECT_TRUE(std::is_sorted(once.begin(), once.end(), [](const Reading& a, const Reading& b) {
    return a.time_s < b.time_s;
  }));
}

TEST(Simulator, RssiSiteIsDeterministicToo) {
  const Site site = paper_site("paper-standard-rssi");
  EXPECT_TRUE(same(run(site, 11, 600), run(site, 11, 600)));
  EXPECT_FALSE(same(run(site, 11, 600), run(site, 12, 600)));
}

TEST(Simulator, MeanRssiFallsWithDistanceAtTheConfiguredSlope) {
  std::vector<Vec3> tags;
  for (double d : {1.0, 2.0, 4.0, 8.0, 16.0, 32.0}) tags.emplace_back(d, 0, 0);
  const Site site =
      parse_site(site_json("RSSI_DBM", tags,
                           quiet({{"path_loss_exponent", "2.8"},
                                  {"reference_power_dbm", "-42"},
                                  {"profile", "\"DAY\""},
                                  {"day", R"({"fading_sigma_db":3,"blockage_rate_per_hour":0})"}})),
                 "slope.json");
  const auto means = mean_by_tag(run(site, 3, 6 * 3600.0));
  ASSERT_EQ(means.size(), tags.size());
  // Least-squares line of mean RSSI against 10 log10(d).
  double sx = 0, sy = 0, sxx = 0, sxy = 0;
  for (std::uint32_t i = 0; i < tags.size(); ++i) {
    const double x = 10 * std::log10(tags[i].x()), y = means.at(i);
    sx += x, sy += y, sxx += x * x, sxy += x * y;
  }
  const double n = double(tags.size());
  const double slope = (n * sxy - sx * sy) / (n * sxx - sx * sx);
  const double intercept = (sy - slope * sx) / n;
  EXPECT_NEAR(slope, -2.8, 0.03);
  EXPECT_NEAR(intercept, -42, 0.3);
}

TEST(Simulator, PartitionLowersRssiByItsAttenuation) {
  // Two tags 5 m from the reader; only the second one's path crosses the wall.
  const Site site = parse_site(
      site_json("RSSI_DBM", {Vec3(5, 0, 0), Vec3(0, 5, 0)},
                quiet({{"profile", "\"NIGHT\""},
                       {"night", R"({"fading_sigma_db":2,"blockage_rate_per_hour":0})"},
                       {"walls", R"([{"id":"w","from":{"x":-1,"y":2},"to":{"x":1,"y":2},)"
                                 R"("attenuation_db":7.5}])"}})),
      "wall.json");
  const auto means = mean_by_tag(run(site, 5, 4 * 3600.0));
  EXPECT_NEAR(means.at(0) - means.at(1), 7.5, 0.25);
}

TEST(Simulator, DayFadesMoreThanNight) {
  auto spread = [](const std::string& profile) {
    const Site site = parse_site(
        site_json("RSSI_DBM", {Vec3(3, 0, 0)},
                  quiet({{"profile", "\"" + profile + "\""},
                         {"day", R"({"fading_sigma_db":3,"blockage_rate_per_hour":0})"},
                         {"night", R"({"fading_sigma_db":1,"blockage_rate_per_hour":0})"}})),
        "activity.json");
    const auto readings = run(site, 9, 4 * 3600.0);
    double sum = 0, sq = 0;
    for (const auto& r : readings) sum += r.value, sq += r.value * r.value;
    const double n = double(readings.size());
    return std::sqrt(sq / n - (sum / n) * (sum / n));
  };
  const double day = spread("DAY"), night = spread("NIGHT");
  EXPECT_NEAR(day, 3.0, 0.2);
  EXPECT_NEAR(night, 1.0, 0.1);
}

TEST(Simulator, BlockingPeopleLowerTheMeanOnlyWhenPresent) {
  auto mean_rssi = [](double rate) {
    const Site site =
        parse_site(site_json("RSSI_DBM", {Vec3(3, 0, 0)},
                             quiet({{"profile", "\"DAY\""},
                                    {"blockage_attenuation_db", "10"},
                                    {"blockage_duration_s", "120"},
                                    {"day", "{\"fading_sigma_db\":0,\"blockage_rate_per_hour\":" +
                                                std::to_string(rate) + "}"}})),
                   "blocking.json");
    return mean_by_tag(run(site, 4, 48 * 3600.0)).at(0);
  };
  // Blockings arrive as a Poisson process and overlap: blocked a fraction
  // 1 - exp(-rate * duration) of the time.
  const double rate = 3.0;
  const double expected_drop = 10.0 * (1 - std::exp(-rate * 120 / 3600.0));
  EXPECT_NEAR(mean_rssi(0) - mean_rssi(rate), expected_drop, 0.35 * expected_drop);
}

TEST(Simulator, TagsAtOneSpotDifferByTheirTransmitPower) {
  const std::vector<Vec3> spot(6, Vec3(2, 1, 0));
  auto spread = [&](double sigma) {
    const Site site = parse_site(
        site_json("RSSI_DBM", spot, quiet({{"tag_power_sigma_db", std::to_string(sigma)}})),
        "power.json");
    auto means = mean_by_tag(run(site, 21, 3600.0));
    auto [lo, hi] = std::minmax_element(means.begin(), means.end(),
                                        [](auto& a, auto& b) { return a.second < b.second; });
    return hi->second - lo->second;
  };
  EXPECT_LT(spread(0), 1e-9);
  EXPECT_GT(spread(3), 1.0);
}

TEST(Simulator, ShadowingIsSpatiallyCorrelated) {
  // Static power (no fading) of tags along a line: neighbours 0.2 m apart see
  // similar shadowing, tags 20 m apart independent offsets.
  std::vector<Vec3> tags;
  for (int i = 0; i < 200; ++i) tags.emplace_back(10 + 0.2 * i, 5, 0);
  const Site site = parse_site(site_json("RSSI_DBM", tags,
                                         quiet({{"shadowing_sigma_db", "6"},
                                                {"shadowing_correlation_m", "2"},
                                                {"path_loss_exponent", "0.000001"}})),
                               "shadow.json");
  const auto means = mean_by_tag(run(site, 2, 60.0));
  ASSERT_EQ(means.size(), tags.size());
  double near = 0, far = 0;
  int n_near = 0, n_far = 0;
  for (std::uint32_t i = 0; i + 1 < tags.size(); ++i, ++n_near)
    near += std::pow(means.at(i) - means.at(i + 1), 2);
  for (std::uint32_t i = 0; i + 100 < tags.size(); ++i, ++n_far)
    far += std::pow(means.at(i) - means.at(i + 100), 2);
  // Exponential correlation: E[diff^2] = 2 sigma^2 (1 - exp(-d / dc)).
  EXPECT_LT(near / n_near, 0.5 * far / n_far);
  EXPECT_GT(far / n_far, 2 * 36 * 0.3);
}

TEST(Simulator, ScanReportsTheLowestDetectingRangeOncePerCycle) {
  // 9 m at exponent 2.5 from -40 dBm: -63.9 dBm, between the thresholds of
  // range 4 (-60) and range 5 (-65).
  const Site site = parse_site(site_json("POWER_LEVEL", {Vec3(9, 0, 0)}, quiet()), "scan.json");
  const auto readings = run(site, 1, 10 * 240.0);
  ASSERT_EQ(readings.size(), 9u);  // the cycle ending at 2400 s is not in [0, 2400)
  for (std::size_t i = 0; i < readings.size(); ++i) {
    EXPECT_EQ(readings[i].value, 5.0);  // -63.9 >= -65 (range 5), < -60 (range 4)
    EXPECT_DOUBLE_EQ(readings[i].time_s, 240.0 * double(i + 1));
  }
}

TEST(Simulator, ScanWithCustomRangesAndDwell) {
  const Site site = parse_site(site_json("POWER_LEVEL", {Vec3(1, 0, 0), Vec3(4, 0, 0)},
                                         quiet({{"range_thresholds_dbm", "[-30,-50,-70]"},
                                                {"range_dwell_s", "10"},
                                                {"beacon_interval_s", "2"}})),
                               "scan3.json");
  // 1 m: -40 dBm -> range 2; 4 m: -55 dBm -> range 3. Cycles of 30 s.
  const auto readings = run(site, 1, 301.0);
  ASSERT_EQ(readings.size(), 20u);
  for (const auto& r : readings) {
    EXPECT_EQ(r.value, r.tag == 0 ? 2.0 : 3.0);
    EXPECT_EQ(std::fmod(r.time_s, 30.0), 0.0);
  }
}

TEST(Simulator, BeaconsAverageTheConfiguredInterval) {
  const Site site = parse_site(site_json("RSSI_DBM", {Vec3(2, 0, 0)}, quiet()), "beacons.json");
  const auto readings = run(site, 6, 20 * 3600.0);
  EXPECT_NEAR(double(readings.size()), 20 * 3600.0 / 7.5, 0.03 * 20 * 3600.0 / 7.5);
  for (std::size_t i = 1; i < readings.size(); ++i) {
    const double gap = readings[i].time_s - readings[i - 1].time_s;
    EXPECT_GE(gap, 3.75 - 1e-9);
    EXPECT_LE(gap, 11.25 + 1e-9);
  }
}

TEST(Simulator, ReaderDecodesAtMostItsCapacityPerWindow) {
  const std::vector<Vec3> many(40, Vec3(1, 1, 0));
  const Site site = parse_site(
      site_json("RSSI_DBM", many, quiet({{"reader_capacity", "10"}, {"capacity_window_s", "7.5"}})),
      "capacity.json");
  const auto readings = run(site, 8, 600.0);
  std::map<std::int64_t, int> per_window;
  for (const auto& r : readings) ++per_window[std::int64_t(std::floor(r.time_s / 7.5))];
  ASSERT_FALSE(per_window.empty());
  for (const auto& [w, n] : per_window) EXPECT_LE(n, 10) << "window " << w;
  EXPECT_GE(per_window.size(), 75u);  // saturated: every window full
}

TEST(Simulator, LostBeaconsFollowTheLossProbability) {
  auto count = [](double loss) {
    const Site site =
        parse_site(site_json("RSSI_DBM", {Vec3(2, 0, 0)},
                             quiet({{"beacon_loss_probability", std::to_string(loss)}})),
                   "loss.json");
    return double(run(site, 10, 20 * 3600.0).size());
  };
  EXPECT_NEAR(count(0.3) / count(0), 0.7, 0.03);
}

TEST(Simulator, MovingTagFollowsItsPathAndTruthMatches) {
  const Site site = parse_site(R"({"readers":[{"id":"R","position":{"x":0,"y":0}}],
      "reference_tags":[{"id":"A","position":{"x":1,"y":1}}],
      "tracking_tags":[{"id":"M","position":{"x":0,"y":0},"path":[{"x":10,"y":0},{"x":10,"y":5}],
                        "speed_mps":0.5},
                       {"id":"S","position":{"x":3,"y":3}}],
      "simulation":{"truth_interval_s":2,"beacon_interval_s":1}})",
                               "moving.json");
  Simulator sim(site, 1);
  ASSERT_TRUE(sim.is_moving(0));
  ASSERT_FALSE(sim.is_moving(1));
  EXPECT_TRUE(sim.true_position(0, 0).isApprox(Vec3(0, 0, 0)));
  EXPECT_TRUE(sim.true_position(0, 10).isApprox(Vec3(5, 0, 0)));
  EXPECT_TRUE(sim.true_position(0, 24).isApprox(Vec3(10, 2, 0)));
  EXPECT_TRUE(sim.true_position(0, 30).isApprox(Vec3(10, 5, 0)));  // end of the route ...
  EXPECT_TRUE(sim.true_position(0, 36).isApprox(Vec3(10, 2, 0)));  // ... and back
  EXPECT_TRUE(sim.true_position(0, 60).isApprox(Vec3(0, 0, 0)));
  EXPECT_TRUE(sim.true_position(1, 1234).isApprox(Vec3(3, 3, 0)));

  const TruthFile truth = simulated_truth(sim, site, 100);
  const auto& rows = truth.by_tag.at("M");
  ASSERT_EQ(rows.size(), 50u);  // every 2 s in [0, 100)
  for (const auto& row : rows)
    EXPECT_TRUE(row.position.isApprox(sim.true_position(0, row.time_s), 1e-12)) << row.time_s;
  ASSERT_EQ(truth.by_tag.at("S").size(), 1u);

  // Readings of the moving tag get weaker as it walks away from the reader.
  std::vector<Reading> readings;
  sim.advance(30, readings);
  double early = 0, late = 0;
  int n_early = 0, n_late = 0;
  for (const auto& r : readings) {
    if (r.tag != 1) continue;  // TagTable: A = 0, M = 1, S = 2
    if (r.time_s < 8) early += r.value, ++n_early;
    if (r.time_s > 22) late += r.value, ++n_late;
  }
  ASSERT_GT(n_early, 0);
  ASSERT_GT(n_late, 0);
  EXPECT_GT(early / n_early, late / n_late + 5);
}

// Expects the Simulator to reject `simulation` with a message naming `field`.
void expect_rejected(const std::string& simulation, const std::string& field) {
  try {
    // The site loader already checks the section, naming the file.
    const Site site = parse_site(site_json("POWER_LEVEL", {Vec3(1, 1, 0)}, simulation), "bad.json");
    Simulator sim(site, 1);
    FAIL() << "accepted " << simulation;
  } catch (const SiteError& e) {
    EXPECT_NE(std::string(e.what()).find(field), std::string::npos) << e.what();
    EXPECT_EQ(std::string(e.what()).find('\n'), std::string::npos);
  }
}

TEST(Simulator, RejectsBadParametersNamingTheField) {
  expect_rejected("\"path_loss_exponent\":-1", "simulation.path_loss_exponent");
  expect_rejected("\"path_loss_exponent\":0", "simulation.path_loss_exponent");
  expect_rejected("\"reference_distance_m\":0", "simulation.reference_distance_m");
  expect_rejected("\"shadowing_sigma_db\":-2", "simulation.shadowing_sigma_db");
  expect_rejected("\"shadowing_correlation_m\":0", "simulation.shadowing_correlation_m");
  expect_rejected("\"shadowing_components\":0", "simulation.shadowing_components");
  expect_rejected("\"tag_power_sigma_db\":\"NaN\"", "simulation.tag_power_sigma_db");
  expect_rejected("\"beacon_interval_s\":0", "simulation.beacon_interval_s");
  expect_rejected("\"beacon_jitter\":1", "simulation.beacon_jitter");
  expect_rejected("\"beacon_loss_probability\":1", "simulation.beacon_loss_probability");
  expect_rejected("\"reader_capacity\":0", "simulation.reader_capacity");
  expect_rejected("\"range_thresholds_dbm\":[-40,-40]", "simulation.range_thresholds_dbm[1]");
  expect_rejected("\"range_thresholds_dbm\":[-40,\"Infinity\"]",
                  "simulation.range_thresholds_dbm[1]");
  expect_rejected("\"range_dwell_s\":0", "simulation.range_dwell_s");
  expect_rejected("\"rssi_step_db\":0", "simulation.rssi_step_db");
  expect_rejected("\"day_start_h\":20,\"day_end_h\":8", "simulation.day_end_h");
  expect_rejected("\"day\":{\"fading_sigma_db\":-1}", "simulation.day.fading_sigma_db");
  expect_rejected("\"night\":{\"blockage_rate_per_hour\":-1}",
                  "simulation.night.blockage_rate_per_hour");
  expect_rejected("\"blockage_duration_s\":0", "simulation.blockage_duration_s");
  expect_rejected(
      "\"walls\":[{\"from\":{\"x\":1,\"y\":1},\"to\":{\"x\":1,\"y\":1},\"attenuation_db\":3}]",
      "simulation.walls[0].to");
  expect_rejected(
      "\"walls\":[{\"from\":{\"x\":0,\"y\":1},\"to\":{\"x\":1,\"y\":1},\"attenuation_db\":-3}]",
      "simulation.walls[0].attenuation_db");
  expect_rejected("\"carrier_frequency_hz\":0", "simulation.carrier_frequency_hz");
  expect_rejected("\"multipath_components\":5000", "simulation.multipath_components");
  expect_rejected("\"truth_interval_s\":0", "simulation.truth_interval_s");
}

TEST(Simulator, RejectsUnknownSimulationKeyAndMissingPositions) {
  EXPECT_THROW(parse_site(site_json("RSSI_DBM", {Vec3(1, 1, 0)}, "\"path_loss\":2"), "x.json"),
               SiteError);
  const Site no_reader_position = parse_site(
      R"({"readers":[{"id":"R"}],"reference_tags":[{"id":"A","position":{"x":1,"y":1}}]})", "x");
  try {
    Simulator sim(no_reader_position, 1);
    FAIL();
  } catch (const SiteError& e) {
    EXPECT_NE(std::string(e.what()).find("readers[0].position"), std::string::npos) << e.what();
  }
  const Site no_truth = parse_site(
      R"({"readers":[{"id":"R","position":{"x":0,"y":0}}],"tracking_tags":[{"id":"T"}]})", "x");
  try {
    Simulator sim(no_truth, 1);
    FAIL();
  } catch (const SiteError& e) {
    EXPECT_NE(std::string(e.what()).find("tracking_tags[0].position"), std::string::npos)
        << e.what();
  }
}

// The screened link setup against the exact reference evaluation: the same
// links (count and mean powers, seen through the readings they give) on the
// paper's testbeds, a wall, a 3D site, the warehouse floor with its 10,000
// reference tags, and synthetic sites that force the rarer paths (arguments
// too large for the fast cosine, no shadowing, no multipath, strong K).
void expect_same_links(const Site& site, std::uint64_t seed, double duration,
                       std::size_t* exact_evaluations = nullptr) {
  Simulator exact(site, seed, LinkSetup::Exact), screened(site, seed, LinkSetup::Screened);
  EXPECT_EQ(exact.exact_link_evaluations(), 0u);
  ASSERT_EQ(exact.link_count(), screened.link_count());
  std::vector<Reading> a, b;
  exact.advance(duration, a);
  screened.advance(duration, b);
  EXPECT_FALSE(a.empty());
  EXPECT_TRUE(same(a, b)) << a.size() << " readings against " << b.size();
  if (exact_evaluations) *exact_evaluations = screened.exact_link_evaluations();
}

std::string grid_site_json(const std::string& simulation) {
  return R"({"name":"grid","signal":"RSSI_DBM","readers":[)"
         R"({"id":"A","position":{"x":0,"y":0,"z":3}},{"id":"B","position":{"x":40,"y":0,"z":3}},)"
         R"({"id":"C","position":{"x":0,"y":40,"z":3}},{"id":"D","position":{"x":40,"y":40,"z":3}}],)"
         R"("reference_grid":{"id_prefix":"G","origin":{"x":0.25,"y":0.25,"z":1},)"
         R"("spacing":{"x":0.5,"y":0.5,"z":0},"count_x":80,"count_y":80},)"
         R"("simulation":{)" +
         simulation + "}}";
}

TEST(Simulator, ScreenedLinkSetupGivesTheExactLinksAndReadings) {
  for (const char* name :
       {"paper-standard", "paper-partition", "paper-standard-rssi", "shelf-3d"}) {
    SCOPED_TRACE(name);
    expect_same_links(paper_site(name), 5, 1800);
  }
  std::size_t exact_evaluations = 0;
  expect_same_links(paper_site("warehouse-walk"), 3, 10, &exact_evaluations);
  // Some pairs of this floor land where only the exact evaluation can tell.
  EXPECT_GT(exact_evaluations, 0u);
  for (const char* simulation :
       {R"("path_loss_exponent":3.5,"sensitivity_dbm":-70)",
        R"("shadowing_correlation_m":1e-8,"sensitivity_dbm":-70)",
        R"("shadowing_sigma_db":0,"sensitivity_dbm":-75)",
        R"("multipath_components":0,"shadowing_components":7,"sensitivity_dbm":-72)",
        R"("multipath_k_factor_db":12,"multipath_components":5,"sensitivity_dbm":-70)"}) {
    SCOPED_TRACE(simulation);
    expect_same_links(parse_site(grid_site_json(simulation), "grid.json"), 9, 30);
  }
}

TEST(Simulator, BuiltInSitesLoadAndSimulate) {
  for (const char* name :
       {"paper-standard", "paper-placement2", "paper-3readers", "paper-dense", "paper-dense-2",
        "paper-sparse", "paper-sparse-2", "paper-partition", "paper-standard-rssi", "shelf-3d"}) {
    SCOPED_TRACE(name);
    const Site site = paper_site(name);
    EXPECT_FALSE(site.comment.empty());
    EXPECT_EQ(site.name, name);
    const auto readings = run(site, 1, 1200);
    std::set<std::uint32_t> heard;
    for (const auto& r : readings) heard.insert(r.tag);
    EXPECT_EQ(heard.size(), site.reference_tags.size() + site.tracking_tags.size());
  }
}

}  // namespace
}  // namespace landmarc

namespace landmarc {
namespace {

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p, std::ios::binary);
  std::ostringstream s;
  s << in.rdbuf();
  return s.str();
}

int run_cli(const std::string& args, const std::filesystem::path& err) {
  const std::string cmd = std::string(LANDMARC_CLI_PATH) + " " + args + " 2>" + err.string();
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

TEST(SimulateCommand, SameSeedSameBytesAndBadParametersExit2) {
  const auto dir =
      std::filesystem::temp_directory_path() / ("landmarc-sim-" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string site = std::string(LANDMARC_SITES_DIR) + "/paper-standard.json";
  auto simulate = [&](const std::string& tag, int seed) {
    return run_cli("simulate --site " + site + " --duration 7200 --seed " + std::to_string(seed) +
                       " --readings " + (dir / (tag + "-r.csv")).string() + " --truth " +
                       (dir / (tag + "-t.csv")).string(),
                   dir / "err.txt");
  };
  ASSERT_EQ(simulate("a", 4), 0);
  ASSERT_EQ(simulate("b", 4), 0);
  ASSERT_EQ(simulate("c", 5), 0);
  EXPECT_EQ(slurp(dir / "a-r.csv"), slurp(dir / "b-r.csv"));
  EXPECT_EQ(slurp(dir / "a-t.csv"), slurp(dir / "b-t.csv"));
  EXPECT_NE(slurp(dir / "a-r.csv"), slurp(dir / "c-r.csv"));
  EXPECT_EQ(slurp(dir / "a-r.csv").rfind("time_s,reader_id,tag_id,value\n", 0), 0u);

  std::ofstream(dir / "bad.json") << R"({"readers":[{"id":"R","position":{"x":0,"y":0}}],
      "reference_tags":[{"id":"A","position":{"x":1,"y":1}}],
      "simulation":{"path_loss_exponent":-2}})";
  EXPECT_EQ(run_cli("simulate --site " + (dir / "bad.json").string() +
                        " --duration 60 --seed 1 --readings " + (dir / "x.csv").string() +
                        " --truth " + (dir / "y.csv").string(),
                    dir / "err.txt"),
            2);
  const std::string err = slurp(dir / "err.txt");
  EXPECT_NE(err.find("bad.json"), std::string::npos) << err;
  EXPECT_NE(err.find("simulation.path_loss_exponent"), std::string::npos) << err;
  EXPECT_EQ(run_cli("simulate --site " + site + " --duration -5 --seed 1 --readings x --truth y",
                    dir / "err.txt"),
            2);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace landmarc
