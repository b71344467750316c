// The hub part of the dashboard in real headless Chromium: the page of
// landmarc-dashboard-demo reads a real landmarc-hub (?hub=URL) that gets
// LocationEstimates over DDS from the test publisher. The hub's zones are
// drawn on the map (one from the site file, one created from the page over
// CORS at run time), a tag walking through a zone lists its entry and exit
// as they happen, the playback control replays the tag's stored track,
// point by point, and the back-in-time control shows every tag at an instant. Screenshots are kept
// in the build tree.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <thread>

#include "../observability/headless_chromium.hpp"
#include "../support/own_domain.hpp"
#include "../support/temp_dir.hpp"

namespace landmarc {
namespace {

namespace fs = std::filesystem;
using testing::ChildProcess;
using testing::HeadlessChromium;
using namespace std::chrono_literals;

const std::string kDemo = LANDMARC_DASHBOARD_DEMO;
const std::string kHub = LANDMARC_HUB;
const std::string kPublisher = LANDMARC_FIX_PUBLISHER;
const std::string kQos = LANDMARC_QOS_FILE;
const fs::path kArtifacts = LANDMARC_TEST_ARTIFACT_DIR;
const std::string kSite = std::string(LANDMARC_SITES_DIR) + "/paper-standard.json";
const std::string kToken = "browser-write-token-0123456789";

void save(const fs::path& path, const std::string& bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream(path, std::ios::binary) << bytes;
}

std::string read_file(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// The first match of `re` (group 1) in the file at `path`, waiting up to `limit`.
std::string wait_in_file(const fs::path& path, const std::regex& re, std::chrono::seconds limit) {
  const auto deadline = std::chrono::steady_clock::now() + limit;
  while (std::chrono::steady_clock::now() < deadline) {
    std::smatch m;
    const std::string text = read_file(path);
    if (std::regex_search(text, m, re)) return m[1];
    std::this_thread::sleep_for(50ms);
  }
  return {};
}

// "YYYY-MM-DD HH:MM:SS" of a Unix second, as the page shows times.
std::string utc(std::time_t t) {
  std::tm tm{};
  gmtime_r(&t, &tm);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y-%m-%d %H:%M:%S", &tm);
  return buf;
}

TEST(HubDashboardInChromium, ZonesEventsPlaybackAndBackInTime) {
  testing::TempDir tmp;
  const std::string domain = std::to_string(landmarc::test::own_domain());
  setenv("FASTRTPS_DEFAULT_PROFILES_FILE", kQos.c_str(), 1);

  // The dashboard, with no readings: the hub panel needs only the site map.
  std::ofstream(tmp.path() / "empty.csv") << "time_s,reader_id,tag_id,value\n";
  ChildProcess demo({kDemo, "--site", kSite, "--readings", (tmp.path() / "empty.csv").string(),
                     "--window", "240", "--speed", "0", "--http-port", "0", "--log-level", "warn"},
                    (tmp.path() / "demo.log").string());
  std::string page;
  if (const auto line = demo.read_line(30s)) {
    std::smatch m;
    if (std::regex_search(*line, m, std::regex(R"(listening on (http://127\.0\.0\.1:\d+)/)")))
      page = m[1];
  }
  ASSERT_FALSE(page.empty()) << "the demo did not report its address";

  // The hub, with the paper site and one zone across the middle of the room.
  auto site = nlohmann::json::parse(read_file(kSite));
  site["zones"] = {
      {{"id", "room"},
       {"name", "Room"},
       {"polygon",
        {{{"x", 1}, {"y", 1}}, {{"x", 3}, {"y", 1}}, {{"x", 3}, {"y", 3}}, {{"x", 1}, {"y", 3}}}},
       {"tolerance_m", 0.1}}};
  std::ofstream(tmp.path() / "site.json") << site.dump();
  std::ofstream(tmp.path() / "tokens") << kToken << "\n";
  const auto hub_log = tmp.path() / "hub.log";
  ChildProcess hub({kHub, "--site", (tmp.path() / "site.json").string(), "--domain", domain,
                    "--qos-profiles", kQos, "--id", "browser-hub", "--db",
                    (tmp.path() / "hub.sqlite").string(), "--http-port", "0", "--batch-ms", "20",
                    "--token-file", (tmp.path() / "tokens").string(), "--cors-origin", page},
                   hub_log.string());
  const std::string port =
      wait_in_file(hub_log, std::regex(R"(omlox hub API on http://[^:]+:(\d+)/v2)"), 30s);
  ASSERT_FALSE(port.empty()) << read_file(hub_log);
  const std::string hub_url = "http://127.0.0.1:" + port;

  HeadlessChromium browser(tmp.path() / "profile", 1366, 860, tmp.path() / "chromium.log");
  browser.navigate(page + "/?hub=" + hub_url);
  ASSERT_TRUE(
      browser.wait_for("document.getElementById('hub-state')?.textContent === 'hub live'", 60s))
      << "hub state: "
      << browser.evaluate_or_null("document.getElementById('hub-state')?.textContent");

  // The site's zone, drawn where the site puts it (site y up, SVG y down).
  ASSERT_TRUE(browser.wait_for("document.querySelectorAll('#zones g.zone').length === 1", 20s));
  EXPECT_EQ(browser.evaluate("document.querySelector('#zones g.zone').dataset.zoneId"), "room");
  EXPECT_EQ(
      browser.evaluate("document.querySelector('#zones g.zone polygon').getAttribute('points')"),
      browser.evaluate("[[1,1],[3,1],[3,3],[1,3],[1,1]].map(p => `${mx(p[0])},${my(p[1])}`)"
                       ".join(' ')"));
  EXPECT_EQ(browser.evaluate("document.querySelector('#zones text.zone-label').textContent"),
            "Room");
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#fence-events tbody tr').length"), 0);
  EXPECT_EQ(
      browser.evaluate("getComputedStyle(document.getElementById('no-fence-events')).display"),
      "block");

  // A circle created from the page (CORS preflight and a bearer token) is
  // drawn too, without a reload.
  browser.evaluate("window.made = 0; fetch('" + hub_url +
                   "/v2/fences', {method: 'POST', headers: {Authorization: 'Bearer " + kToken +
                   "', 'Content-Type': 'application/json'}, body: JSON.stringify({id: 'dock', "
                   "region: {type: 'Point', coordinates: [4, 4]}, radius: 0.5})}).then(r => "
                   "window.made = r.status, e => window.made = String(e))");
  ASSERT_TRUE(browser.wait_for("window.made !== 0", 20s));
  ASSERT_EQ(browser.evaluate("window.made"), 201);
  ASSERT_TRUE(browser.wait_for("document.querySelectorAll('#zones g.zone').length === 2", 30s));
  EXPECT_EQ(browser.evaluate("document.querySelector('#zones g.zone[data-zone-id=\"dock\"] "
                             "circle').getAttribute('r')"),
            "0.5");
  EXPECT_EQ(browser.evaluate("document.querySelector('#zones g.zone[data-zone-id=\"dock\"] "
                             "circle').getAttribute('cy')"),
            browser.evaluate("String(my(4))"));

  // A visitor the site does not list walks west to east through the room.
  const std::time_t t0 = std::time(nullptr) - 120;
  constexpr int kSteps = 19;  // x = 0 .. 4.5 in 0.25 m steps, one a second
  {
    std::ofstream fixes(tmp.path() / "walk.csv");
    for (int i = 0; i < kSteps; ++i) fixes << "visitor," << 0.25 * i << ",2,0," << t0 + i << "\n";
  }
  ChildProcess publisher({kPublisher, domain, (tmp.path() / "walk.csv").string(), "1"},
                         (tmp.path() / "publisher.log").string());
  ASSERT_EQ(publisher.wait(120s), 0) << read_file(tmp.path() / "publisher.log");

  ASSERT_TRUE(
      browser.wait_for("document.querySelectorAll('#fence-events tbody tr').length >= 2", 30s))
      << read_file(hub_log);
  std::this_thread::sleep_for(500ms);  // a late, wrong extra event would be listed by now
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#fence-events tbody tr').length"), 2);
  // Newest first: the exit, then the entry, each with its time, tag and zone.
  const auto rows = browser.evaluate(
      "[...document.querySelectorAll('#fence-events tbody tr')].map(r => [r.dataset.event, "
      "...[...r.cells].map(c => c.textContent)])");
  ASSERT_EQ(rows.size(), 2u) << rows.dump();
  EXPECT_EQ(rows[0][0], "region_exit");
  EXPECT_EQ(rows[0][2], "visitor");
  EXPECT_EQ(rows[0][3], "left");
  EXPECT_EQ(rows[0][4], "room");
  EXPECT_EQ(rows[1][0], "region_entry");
  EXPECT_EQ(rows[1][3], "entered");
  EXPECT_EQ(rows[1][4], "room");
  // Entered at x = 1.25 (the first fix past the 0.1 m tolerance), left at 3.25.
  EXPECT_EQ(rows[1][1], utc(t0 + 5));
  EXPECT_EQ(rows[0][1], utc(t0 + 13));
  EXPECT_EQ(
      browser.evaluate("getComputedStyle(document.getElementById('no-fence-events')).display"),
      "none");
  save(kArtifacts / "dashboard-hub-events.png", browser.screenshot());

  // Playback: the visitor joins the tag list, and its stored track replays.
  ASSERT_TRUE(browser.wait_for(
      "[...document.getElementById('playback-tag').options].some(o => o.value === 'visitor')",
      20s));
  browser.evaluate(
      "document.getElementById('playback-tag').value = 'visitor'; "
      "document.getElementById('playback-minutes').value = '10'; "
      "document.getElementById('playback-run').click(); true");
  ASSERT_TRUE(
      browser.wait_for("document.querySelector('#playback polyline.playback-track') !== null", 20s))
      << browser.evaluate_or_null("document.getElementById('playback-time').textContent");
  EXPECT_EQ(browser.evaluate("document.querySelector('#playback polyline.playback-track')"
                             ".getAttribute('points').split(' ').length"),
            kSteps);
  EXPECT_EQ(browser.evaluate("document.querySelector('#playback polyline.playback-track')"
                             ".getAttribute('points').split(' ')[0]"),
            browser.evaluate("`${mx(0)},${my(2)}`"));
  // The dot walks the track and stops at its newest point (about ten seconds).
  ASSERT_TRUE(browser.wait_for(
      "document.getElementById('playback-time').textContent === '" + utc(t0 + kSteps - 1) + "'",
      60s))
      << browser.evaluate_or_null("document.getElementById('playback-time').textContent");
  EXPECT_EQ(browser.evaluate("Number(document.querySelector('#playback circle.playback-dot')"
                             ".getAttribute('cx'))"),
            browser.evaluate("mx(4.5)"));
  EXPECT_EQ(browser.evaluate("document.getElementById('playback-scrub').value"),
            std::to_string(kSteps - 1));
  save(kArtifacts / "dashboard-hub-playback.png", browser.screenshot());
  // The scrubber goes back in time: the dot to the first point, its time shown.
  browser.evaluate(
      "const s = document.getElementById('playback-scrub'); s.value = '0'; "
      "s.dispatchEvent(new Event('input')); true");
  EXPECT_EQ(browser.evaluate("document.getElementById('playback-time').textContent"), utc(t0));
  EXPECT_EQ(browser.evaluate("Number(document.querySelector('#playback circle.playback-dot')"
                             ".getAttribute('cx'))"),
            browser.evaluate("mx(0)"));

  // Back in time: every tag where it was at an instant (the visitor at
  // t0 + 5 s, x = 1.25), and nothing before its first fix.
  auto snapshot_at = [&](std::time_t t) {
    std::string at = utc(t);
    at[10] = 'T';
    browser.evaluate(
        "document.getElementById('snapshot-info').textContent = ''; "
        "document.getElementById('snapshot-at').value = '" +
        at +
        "'; "
        "document.getElementById('snapshot-run').click(); true");
    return browser.wait_for("document.getElementById('snapshot-info').textContent !== ''", 20s);
  };
  ASSERT_TRUE(snapshot_at(t0 + 5));
  EXPECT_EQ(browser.evaluate("document.getElementById('snapshot-info').textContent"),
            "1 tags at " + utc(t0 + 5));
  EXPECT_EQ(
      browser.evaluate("document.querySelector('#snapshot circle.snapshot-dot').dataset.tagId"),
      "visitor");
  EXPECT_EQ(browser.evaluate("Number(document.querySelector('#snapshot circle.snapshot-dot')"
                             ".getAttribute('cx'))"),
            browser.evaluate("mx(1.25)"));
  save(kArtifacts / "dashboard-hub-back-in-time.png", browser.screenshot());
  ASSERT_TRUE(snapshot_at(t0 - 100));
  EXPECT_EQ(browser.evaluate("document.querySelectorAll('#snapshot circle.snapshot-dot').length"),
            0);

  EXPECT_EQ(hub.stop(), 0);
  EXPECT_EQ(demo.stop(), 0);
}

}  // namespace
}  // namespace landmarc
