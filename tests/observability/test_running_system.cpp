// The endpoints and the dashboard against the running system: simulating
// gateway, aggregator, locator and accuracy monitor as real processes on a
// DDS domain of their own; the monitor's JSON API, /metrics and /healthz
// over HTTP, then the dashboard in headless Chromium.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>
#include <sstream>
#include <thread>

#include "../support/own_domain.hpp"
#include "../support/temp_dir.hpp"
#include "headless_chromium.hpp"
#include "landmarc/site.hpp"
// Last: <resolv.h> (pulled in by httplib) defines a macro that breaks Eigen.
#include <httplib.h>

namespace landmarc {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using testing::ChildProcess;
using testing::HeadlessChromium;

const std::string kBin = LANDMARC_SERVICE_BIN;
const std::string kSite = std::string(LANDMARC_SITES_DIR) + "/paper-standard-rssi.json";
const fs::path kArtifacts = LANDMARC_TEST_ARTIFACT_DIR;

std::string read_file(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream s;
  s << in.rdbuf();
  return s.str();
}

// GET on 127.0.0.1: (status, body); status 0 when unreachable.
std::pair<int, std::string> http_get(int port, const std::string& path) {
  httplib::Client client("127.0.0.1", port);
  client.set_read_timeout(10, 0);
  auto r = client.Get(path.c_str());
  if (!r) return {0, ""};
  return {r->status, r->body};
}

TEST(RunningSystem, MonitorEndpointsAndDashboard) {
  testing::TempDir tmp;
  const Site site = load_site(kSite);
  const std::string domain = std::to_string(landmarc::test::own_domain());
  auto common = [&](const std::string& id) {
    return std::vector<std::string>{"--site", kSite, "--domain",       domain,
                                    "--id",   id,    "--qos-profiles", LANDMARC_QOS_FILE};
  };
  auto start = [&](const std::string& exe, const std::string& id, std::vector<std::string> extra) {
    std::vector<std::string> argv{kBin + "/" + exe};
    for (auto& a : common(id)) argv.push_back(a);
    for (auto& a : extra) argv.push_back(a);
    return std::make_unique<ChildProcess>(argv, (tmp.path() / (id + ".log")).string());
  };
  auto monitor = start(
      "landmarc-monitor", "mon",
      {"--window", "10", "--report-period", "0.5", "--http-host", "127.0.0.1", "--http-port", "0"});
  auto locator = start("landmarc-locator", "loc", {"--http-port", "0"});
  auto aggregator = start("landmarc-aggregator", "agg", {"--window", "10", "--http-port", "0"});
  auto gateway = start("landmarc-gateway", "gw", {"--source", "sim", "--speed", "10"});

  // The monitor logs where it serves the dashboard.
  int port = 0;
  for (int i = 0; i < 300 && port == 0; ++i) {
    std::smatch m;
    const auto log = read_file(tmp.path() / "mon.log");
    if (std::regex_search(log, m, std::regex(R"(dashboard on http://127\.0\.0\.1:(\d+)/)")))
      port = std::stoi(m[1]);
    else
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  ASSERT_GT(port, 0) << read_file(tmp.path() / "mon.log");

  // Every tracking tag estimated (bounded wait: 8 windows of 10 s at 10x).
  json estimates;
  for (int i = 0; i < 600; ++i) {
    const auto [status, body] = http_get(port, "/api/estimates");
    if (status == 200) {
      estimates = json::parse(body);
      if (estimates["count"] == site.tracking_tags.size()) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_EQ(estimates["count"], site.tracking_tags.size()) << read_file(tmp.path() / "mon.log");
  for (const auto& t : estimates["tags"]) {
    EXPECT_EQ(t["kind"], "tracking");
    EXPECT_FALSE(t["error_m"].is_null()) << t.dump();  // static truth from the site
  }

  // Healthy once the monitor's readers are matched. A match can drop for a
  // moment on a loaded machine (the participants' leases are short and a
  // lost one is rediscovered at once), so the answer is awaited, not
  // sampled once.
  auto health = http_get(port, "/healthz");
  for (int i = 0; i < 75 && health.first != 200; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    health = http_get(port, "/healthz");
  }
  EXPECT_EQ(health.first, 200) << health.second << read_file(tmp.path() / "mon.log");
  const auto site_json = json::parse(http_get(port, "/api/site").second);
  EXPECT_EQ(site_json["name"], site.name);
  EXPECT_EQ(site_json["reference_tags"].size(), site.reference_tags.size());
  json accuracy;
  for (int i = 0; i < 100; ++i) {
    accuracy = json::parse(http_get(port, "/api/accuracy").second);
    if (accuracy["scopes"].contains("all") && accuracy["scopes"].contains("reference-loo")) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_TRUE(accuracy["scopes"].contains("all")) << accuracy.dump();
  EXPECT_TRUE(accuracy["scopes"].contains("reference-loo")) << accuracy.dump();
  EXPECT_FALSE(accuracy["cdf"]["tracking"].empty());
  const auto alarms = json::parse(http_get(port, "/api/alarms").second);
  EXPECT_TRUE(alarms["alarms"].is_array());
  const auto metrics = http_get(port, "/metrics");
  EXPECT_EQ(metrics.first, 200);
  EXPECT_NE(metrics.second.find("landmarc_estimates_received_total{service=\"monitor\"}"),
            std::string::npos);
  EXPECT_NE(
      metrics.second.find("landmarc_dds_matched_endpoints{service=\"monitor\",role=\"reader\","
                          "topic=\"landmarc/locations\"} 1"),
      std::string::npos)
      << metrics.second;

  // The locator's own /metrics counts what it wrote.
  std::smatch m;
  const auto loc_log = read_file(tmp.path() / "loc.log");
  ASSERT_TRUE(std::regex_search(loc_log, m, std::regex(R"(on 127\.0\.0\.1:(\d+))"))) << loc_log;
  const auto loc_metrics = http_get(std::stoi(m[1]), "/metrics").second;
  EXPECT_NE(loc_metrics.find("landmarc_estimates_total{service=\"locator\"}"), std::string::npos);
  EXPECT_EQ(loc_metrics.find("landmarc_estimates_total{service=\"locator\"} 0\n"),
            std::string::npos);

  {
    HeadlessChromium browser(tmp.path() / "profile", 1366, 860, tmp.path() / "chromium.log");
    browser.navigate("http://127.0.0.1:" + std::to_string(port) + "/");
    ASSERT_TRUE(browser.wait_for("document.querySelectorAll('#estimates g.tag').length === " +
                                     std::to_string(site.tracking_tags.size()),
                                 std::chrono::seconds(60)));
    std::set<std::string> drawn, expected;
    for (const auto& id : browser.evaluate(
             "[...document.querySelectorAll('#estimates g.tag')].map(g => g.dataset.tagId)"))
      drawn.insert(id.get<std::string>());
    for (const auto& t : site.tracking_tags) expected.insert(t.id);
    EXPECT_EQ(drawn, expected);
    const auto png = browser.screenshot();
    fs::create_directories(kArtifacts);
    std::ofstream(kArtifacts / "dashboard-running-system.png", std::ios::binary) << png;
    EXPECT_GT(png.size(), 10000u);
  }

  EXPECT_EQ(gateway->stop(), 0) << read_file(tmp.path() / "gw.log");
  EXPECT_EQ(aggregator->stop(), 0) << read_file(tmp.path() / "agg.log");
  EXPECT_EQ(locator->stop(), 0) << read_file(tmp.path() / "loc.log");
  EXPECT_EQ(monitor->stop(), 0) << read_file(tmp.path() / "mon.log");
}

}  // namespace
}  // namespace landmarc
