// The dashboard in real headless Chromium, served by the real HTTP server of
// landmarc-dashboard-demo replaying simulated readings of the paper's
// testbed: the page loads, follows the live stream, draws every tracking tag,
// and a screenshot is kept in the build tree as a test artifact.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <regex>
#include <set>

#include "../support/temp_dir.hpp"
#include "headless_chromium.hpp"
#include "landmarc/simulator.hpp"
#include "landmarc/site.hpp"
#include "landmarc/tag_table.hpp"

namespace landmarc {
namespace {

namespace fs = std::filesystem;
using testing::ChildProcess;
using testing::HeadlessChromium;

const std::string kDemo = LANDMARC_DASHBOARD_DEMO;
const fs::path kArtifacts = LANDMARC_TEST_ARTIFACT_DIR;
const std::string kSite = std::string(LANDMARC_SITES_DIR) + "/paper-standard.json";
constexpr double kWindow = 240;      // one scan cycle of the power-level readers
constexpr double kDuration = 3600;   // 15 windows

// Simulated readings of the site, as the CSV of CONTRACT section 2.
void write_readings(const Site& site, const fs::path& path, double duration) {
  TagTable tags(site);
  Simulator sim(site, 3);
  std::vector<Reading> readings;
  sim.advance(duration, readings);
  std::ofstream out(path);
  out << "time_s,reader_id,tag_id,value\n";
  for (const auto& r : readings)
    out << r.time_s << ',' << site.readers[r.reader].id << ',' << tags.id(r.tag) << ','
        << r.value << '\n';
}

struct Demo {
  std::unique_ptr<ChildProcess> process;
  std::string url;
};

Demo start_demo(const fs::path& dir, const fs::path& readings, double speed) {
  Demo d;
  // The replay starts once the page has its live stream open, so every
  // estimate reaches the page over the stream, however slowly it loads.
  d.process = std::make_unique<ChildProcess>(
      std::vector<std::string>{kDemo, "--site", kSite, "--readings", readings.string(),
                               "--window", std::to_string(kWindow), "--speed",
                               std::to_string(speed), "--http-port", "0", "--wait-for-viewer",
                               "--log-level", "warn"},
      (dir / "demo.log").string());
  const auto line = d.process->read_line(std::chrono::seconds(30));
  std::smatch m;
  if (line && std::regex_search(*line, m, std::regex(R"(listening on (http://127\.0\.0\.1:\d+/))")))
    d.url = m[1];
  return d;
}

void save(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

TEST(DashboardInChromium, DrawsEveryTrackingTagLive) {
  testing::TempDir tmp;
  const Site site = load_site(kSite);
  write_readings(site, tmp.path() / "readings.csv", kDuration);
  // 0.25 s per window.
  auto demo = start_demo(tmp.path(), tmp.path() / "readings.csv", kWindow * 4);
  ASSERT_FALSE(demo.url.empty()) << "the demo did not report its address";

  HeadlessChromium browser(tmp.path() / "profile", 1366, 860, tmp.path() / "chromium.log");
  browser.navigate(demo.url);
  const std::string last_window = std::to_string(static_cast<int>(kDuration - kWindow));
  ASSERT_TRUE(browser.wait_for(
      "document.getElementById('site-time').textContent.includes('" + last_window + "')",
      std::chrono::seconds(90)))
      << "the page never showed the last window; site time: "
      << browser.evaluate("document.getElementById('site-time').textContent");
  EXPECT_EQ(browser.evaluate("document.body.dataset.connection"), "live");
  // Drawn from pushed snapshots, never from a reload: one page load only.
  EXPECT_EQ(browser.evaluate("performance.getEntriesByType('navigation').length"), 1);
  EXPECT_GE(browser.evaluate("Number(document.body.dataset.snapshots)"), 2);

  std::set<std::string> drawn;
  for (const auto& id : browser.evaluate(
           "[...document.querySelectorAll('#estimates g.tag')].map(g => g.dataset.tagId)"))
    drawn.insert(id.get<std::string>());
  std::set<std::string> expected;
  for (const auto& t : site.tracking_tags) expected.insert(t.id);
  EXPECT_EQ(drawn, expected);
  // Each has its estimate, its true spot with the error line, and a track.
  for (const auto& id : expected) {
    const std::string g = "document.querySelector('#estimates g.tag[data-tag-id=\"" + id + "\"]')";
    EXPECT_EQ(browser.evaluate(g + ".querySelectorAll('circle.estimate').length"), 1) << id;
    EXPECT_EQ(browser.evaluate(g + ".querySelectorAll('path.truth-mark').length"), 1) << id;
    EXPECT_EQ(browser.evaluate(g + ".querySelectorAll('line.error-line').length"), 1) << id;
    EXPECT_EQ(browser.evaluate(g + ".querySelectorAll('polyline.track').length"), 1) << id;
  }
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#readers rect').length"),
            site.readers.size());
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#references circle').length"),
            site.reference_tags.size());
  EXPECT_GE(browser.evaluate("document.querySelectorAll('#cdf path.cdf-line').length"), 1);
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#tags tbody tr').length"),
            site.tracking_tags.size());

  const auto png = browser.screenshot();
  save(kArtifacts / "dashboard.png", png);
  ASSERT_GT(png.size(), 10000u);
  EXPECT_EQ(png.substr(0, 8), std::string("\x89PNG\r\n\x1a\n", 8));
  EXPECT_EQ(demo.process->stop(), 0);
}

TEST(DashboardInChromium, SaysSoWhenNoDataArrives) {
  testing::TempDir tmp;
  std::ofstream(tmp.path() / "empty.csv") << "time_s,reader_id,tag_id,value\n";
  auto demo = start_demo(tmp.path(), tmp.path() / "empty.csv", 0);
  ASSERT_FALSE(demo.url.empty()) << "the demo did not report its address";

  HeadlessChromium browser(tmp.path() / "profile", 1366, 860, tmp.path() / "chromium.log");
  browser.navigate(demo.url);
  ASSERT_TRUE(browser.wait_for(
      "document.getElementById('banner').textContent.includes('No location estimates')",
      std::chrono::seconds(60)))
      << "banner: " << browser.evaluate("document.getElementById('banner').textContent");
  EXPECT_EQ(browser.evaluate("getComputedStyle(document.getElementById('banner')).display"),
            "block");
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#estimates g.tag').length"), 0);
  save(kArtifacts / "dashboard-no-data.png", browser.screenshot());

  // The monitor going away is reported too, without a reload.
  EXPECT_EQ(demo.process->stop(), 0);
  EXPECT_TRUE(browser.wait_for(
      "document.getElementById('banner').textContent.includes('Connection to the accuracy "
      "monitor lost')",
      std::chrono::seconds(60)));
}

}  // namespace
}  // namespace landmarc
