// Metrics, health and the dashboard's JSON API and live stream, over real
// HTTP on 127.0.0.1 with a free port.
#include <gtest/gtest.h>

#include <atomic>
#include <condition_variable>
#include <mutex>
#include <thread>

#include "landmarc/observability/dashboard.hpp"
#include "landmarc/observability/http_server.hpp"
#include "landmarc/observability/metrics.hpp"
#include "landmarc/site.hpp"
// Last: <resolv.h> (pulled in by httplib) defines a macro that breaks Eigen.
#include <httplib.h>

namespace landmarc::obs {
namespace {

using nlohmann::json;

Site small_site() {
  return parse_site(R"({
    "name": "http-test", "signal": "RSSI_DBM",
    "readers": [{"id": "R1", "position": {"x": 0, "y": 0}},
                {"id": "R2", "position": {"x": 4, "y": 3}}],
    "reference_tags": [{"id": "A", "position": {"x": 1, "y": 1}},
                       {"id": "B", "position": {"x": 3, "y": 1}}],
    "tracking_tags": [{"id": "T1", "position": {"x": 2, "y": 2}}, {"id": "T2"}]
  })",
                    "http-test.json");
}

// The line of the text format that starts with `series` (name and labels).
std::string series_line(const std::string& body, const std::string& series) {
  std::size_t pos = 0;
  while ((pos = body.find(series, pos)) != std::string::npos) {
    if (pos == 0 || body[pos - 1] == '\n') return body.substr(pos, body.find('\n', pos) - pos);
    pos += series.size();
  }
  return "";
}

TEST(Metrics, TextFormatCarriesTheStandardSeries) {
  auto metrics = std::make_shared<ServiceMetrics>("unit");
  metrics->detections_in().Increment(3);
  metrics->detections_rejected("unknown_reader").Increment(2);
  metrics->queue_depth("readings").Set(7);
  metrics->estimates_published(5);
  metrics->estimate_latency().Observe(0.02);
  metrics->set_accuracy("all", 0.8, 1.9, 40);
  metrics->set_alarm("reader_silent", "R2", true);
  metrics->set_matched("landmarc/locations", "writer", 2);
  const auto text = metrics->scrape();
  EXPECT_EQ(series_line(text, "landmarc_detections_in_total{service=\"unit\"}"),
            "landmarc_detections_in_total{service=\"unit\"} 3");
  EXPECT_EQ(
      series_line(text,
                  "landmarc_detections_rejected_total{service=\"unit\",cause=\"unknown_reader\"}"),
      "landmarc_detections_rejected_total{service=\"unit\",cause=\"unknown_reader\"} 2");
  EXPECT_EQ(series_line(text, "landmarc_queue_depth{service=\"unit\",queue=\"readings\"}"),
            "landmarc_queue_depth{service=\"unit\",queue=\"readings\"} 7");
  EXPECT_EQ(series_line(text, "landmarc_estimates_total{service=\"unit\"}"),
            "landmarc_estimates_total{service=\"unit\"} 5");
  EXPECT_EQ(
      series_line(text, "landmarc_estimate_latency_seconds_bucket{service=\"unit\",le=\"0.025\"}"),
      "landmarc_estimate_latency_seconds_bucket{service=\"unit\",le=\"0.025\"} 1");
  EXPECT_EQ(
      series_line(text, "landmarc_estimate_latency_seconds_bucket{service=\"unit\",le=\"0.01\"}"),
      "landmarc_estimate_latency_seconds_bucket{service=\"unit\",le=\"0.01\"} 0");
  EXPECT_EQ(series_line(text, "landmarc_accuracy_p90_meters{service=\"unit\",scope=\"all\"}"),
            "landmarc_accuracy_p90_meters{service=\"unit\",scope=\"all\"} 1.9");
  EXPECT_EQ(
      series_line(text,
                  "landmarc_alarm_active{service=\"unit\",kind=\"reader_silent\",subject=\"R2\"}"),
      "landmarc_alarm_active{service=\"unit\",kind=\"reader_silent\",subject=\"R2\"} 1");
  EXPECT_EQ(series_line(text,
                        "landmarc_dds_matched_endpoints{service=\"unit\",role=\"writer\",topic="
                        "\"landmarc/locations\"}"),
            "landmarc_dds_matched_endpoints{service=\"unit\",role=\"writer\",topic=\"landmarc/"
            "locations\"} 2");
  EXPECT_NE(text.find("# TYPE landmarc_estimates_per_second gauge"), std::string::npos);
  metrics->set_alarm("reader_silent", "R2", false);
  EXPECT_EQ(
      series_line(metrics->scrape(),
                  "landmarc_alarm_active{service=\"unit\",kind=\"reader_silent\",subject=\"R2\"}"),
      "landmarc_alarm_active{service=\"unit\",kind=\"reader_silent\",subject=\"R2\"} 0");
}

TEST(HttpServer, MetricsAndHealthOverHttp) {
  auto metrics = std::make_shared<ServiceMetrics>("unit");
  std::atomic<bool> processing{false};
  HttpServer http(metrics, [&] {
    return processing ? Health{true, "processing"} : Health{false, "no DDS peer matched"};
  });
  const int port = http.start("127.0.0.1", 0);
  ASSERT_GT(port, 0);
  httplib::Client client("127.0.0.1", port);
  auto health = client.Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 503);
  EXPECT_NE(health->body.find("no DDS peer matched"), std::string::npos);
  processing = true;
  health = client.Get("/healthz");
  ASSERT_TRUE(health);
  EXPECT_EQ(health->status, 200);
  metrics->detections_in().Increment(4);
  auto m = client.Get("/metrics");
  ASSERT_TRUE(m);
  EXPECT_EQ(m->status, 200);
  EXPECT_EQ(m->get_header_value("Content-Type"), "text/plain; version=0.0.4; charset=utf-8");
  EXPECT_EQ(series_line(m->body, "landmarc_detections_in_total{service=\"unit\"}"),
            "landmarc_detections_in_total{service=\"unit\"} 4");
  EXPECT_EQ(series_line(m->body, "landmarc_healthy{service=\"unit\"}"),
            "landmarc_healthy{service=\"unit\"} 1");
  auto missing = client.Get("/no/such/page");
  ASSERT_TRUE(missing);
  EXPECT_EQ(missing->status, 404);
  http.stop();
  EXPECT_FALSE(client.Get("/healthz"));
}

TEST(HttpServer, PortInUseIsAClearError) {
  auto metrics = std::make_shared<ServiceMetrics>("unit");
  HttpServer first(metrics, nullptr);
  const int port = first.start("127.0.0.1", 0);
  HttpServer second(metrics, nullptr);
  try {
    second.start("127.0.0.1", port);
    FAIL() << "second server bound a port in use";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("127.0.0.1:" + std::to_string(port)), std::string::npos);
  }
}

TEST(CdfPoints, EmpiricalAndDownsampled) {
  auto small = cdf_points({3, 1, 2, NAN}, 10);
  ASSERT_EQ(small.size(), 3u);
  EXPECT_EQ(small[0], std::make_pair(1.0, 1.0 / 3));
  EXPECT_EQ(small[2], std::make_pair(3.0, 1.0));
  std::vector<double> many;
  for (int i = 1; i <= 1000; ++i) many.push_back(i);
  auto down = cdf_points(many, 100);
  ASSERT_EQ(down.size(), 100u);
  EXPECT_EQ(down.front(), std::make_pair(10.0, 0.01));
  EXPECT_EQ(down.back(), std::make_pair(1000.0, 1.0));
  EXPECT_TRUE(cdf_points({}, 10).empty());
}

class DashboardApi : public ::testing::Test {
 protected:
  void SetUp() override {
    state = std::make_shared<DashboardState>(small_site());
    http = std::make_unique<HttpServer>(std::make_shared<ServiceMetrics>("monitor"), nullptr);
    install_dashboard(*http, state);
    port = http->start("127.0.0.1", 0);
  }
  json get(const std::string& path) {
    httplib::Client client("127.0.0.1", port);
    auto r = client.Get(path.c_str());
    if (!r || r->status != 200) return nullptr;
    EXPECT_EQ(r->get_header_value("Content-Type"), "application/json");
    return json::parse(r->body);
  }
  std::shared_ptr<DashboardState> state;
  std::unique_ptr<HttpServer> http;
  int port = 0;
};

// /api/estimates in pages: at most DashboardLimits::page_tags tags per page
// (a smaller `limit` too), `offset` in tag-id order, `count` the whole
// number; a bad offset or limit is refused with the reason.
TEST(DashboardPages, EstimatesComeInPagesAndBadParametersAreRefused) {
  DashboardLimits limits;
  limits.page_tags = 1;
  auto state = std::make_shared<DashboardState>(small_site(), limits);
  HttpServer http(std::make_shared<ServiceMetrics>("monitor"), nullptr);
  install_dashboard(http, state);
  const int port = http.start("127.0.0.1", 0);
  httplib::Client client("127.0.0.1", port);
  auto page = [&](const std::string& query) {
    auto r = client.Get(("/api/estimates" + query).c_str());
    EXPECT_TRUE(r);
    return std::make_pair(r ? r->status : 0, r ? json::parse(r->body) : json());
  };
  auto [status, first] = page("");
  EXPECT_EQ(first["not_yet_estimated"], json::array({"T1"}));  // capped too
  EXPECT_EQ(first["not_yet_estimated_count"], 2);
  state->add_estimate("T1", 10, Vec3(2, 1, 0), {"A"});
  state->add_estimate("T2", 10, Vec3(1, 1, 0), {"A"});
  std::tie(status, first) = page("");
  EXPECT_EQ(status, 200);
  EXPECT_EQ(first["count"], 2);
  ASSERT_EQ(first["tags"].size(), 1u);
  EXPECT_EQ(first["tags"][0]["tag_id"], "T1");
  EXPECT_EQ(first["limit"], 1);
  auto [status2, second] = page("?offset=1&limit=50");
  EXPECT_EQ(status2, 200);
  ASSERT_EQ(second["tags"].size(), 1u);
  EXPECT_EQ(second["tags"][0]["tag_id"], "T2");
  EXPECT_EQ(second["offset"], 1);
  EXPECT_EQ(page("?offset=9").second["tags"].size(), 0u);
  for (const char* bad : {"?limit=0", "?limit=-1", "?offset=x", "?offset=1e3", "?limit="}) {
    const auto [code, body] = page(bad);
    EXPECT_EQ(code, 400) << bad;
    EXPECT_NE(body.value("error", std::string()).find("whole number"), std::string::npos) << bad;
  }
  http.stop();
}

// Site tags (reference and tracking) and tags the site does not list come
// in one tag-id order; a tag's own figures do not make it estimated.
TEST(DashboardPages, SiteAndUnlistedTagsShareOneIdOrder) {
  DashboardState state(small_site());
  ErrorStats stats;
  stats.count = 3;
  stats.p90_m = 1.5;
  state.set_accuracy("T2", stats, 4);
  state.set_accuracy("all", stats, 4);
  for (const char* id : {"T2", "ZZ", "B", "M", "T1"}) state.add_estimate(id, 5, Vec3(1, 2, 0), {});
  state.set_accuracy("T1", stats, 6);
  auto ids = [](const json& page) {
    std::vector<std::string> out;
    for (const auto& t : page["tags"]) out.push_back(t["tag_id"]);
    return out;
  };
  const auto all = state.estimates_json();
  EXPECT_EQ(all["count"], 5);
  EXPECT_EQ(ids(all), (std::vector<std::string>{"B", "M", "T1", "T2", "ZZ"}));
  EXPECT_EQ(all["tags"][0]["kind"], "reference");
  EXPECT_EQ(all["tags"][1]["kind"], "tracking");
  EXPECT_EQ(all["not_yet_estimated_count"], 0);
  EXPECT_EQ(ids(state.estimates_json({1, 2})), (std::vector<std::string>{"M", "T1"}));
  EXPECT_EQ(ids(state.estimates_json({4, 10})), (std::vector<std::string>{"ZZ"}));
  const auto scopes = state.accuracy_json()["scopes"];
  EXPECT_EQ(scopes.size(), 3u);
  EXPECT_EQ(scopes["T1"]["t_s"], 6);
  EXPECT_EQ(scopes["T2"]["p90_m"], 1.5);
  EXPECT_EQ(scopes["all"]["count"], 3);

  DashboardState figures_only(small_site());
  figures_only.set_accuracy("T1", stats, 4);
  const auto none = figures_only.estimates_json();
  EXPECT_EQ(none["count"], 0);
  EXPECT_EQ(none["tags"].size(), 0u);
  EXPECT_EQ(none["not_yet_estimated_count"], 2);
  EXPECT_EQ(figures_only.accuracy_json()["scopes"]["T1"]["p90_m"], 1.5);
}

// /api/alarms in pages like the estimates: in the order given (active
// first), `active` and `count` the whole numbers, bad parameters refused.
TEST(DashboardPages, AlarmsComeInPagesAndCountTheWhole) {
  DashboardLimits limits;
  limits.page_tags = 2;
  auto state = std::make_shared<DashboardState>(small_site(), limits);
  std::vector<Alarm> alarms;
  for (int i = 0; i < 5; ++i) {
    Alarm a;
    a.kind = AlarmKind::ReferenceTagSilent;
    a.subject = "REF" + std::to_string(i);
    a.active = i < 3;
    a.raised_s = 100 - i;
    alarms.push_back(a);
  }
  state->set_alarms(alarms);
  HttpServer http(std::make_shared<ServiceMetrics>("monitor"), nullptr);
  install_dashboard(http, state);
  const int port = http.start("127.0.0.1", 0);
  httplib::Client client("127.0.0.1", port);
  auto page = [&](const std::string& query) {
    auto r = client.Get(("/api/alarms" + query).c_str());
    EXPECT_TRUE(r);
    return std::make_pair(r ? r->status : 0, r ? json::parse(r->body) : json());
  };
  auto subjects = [](const json& body) {
    std::vector<std::string> out;
    for (const auto& a : body["alarms"]) out.push_back(a["subject"]);
    return out;
  };
  auto [status, first] = page("");
  EXPECT_EQ(status, 200);
  EXPECT_EQ(first["active"], 3);
  EXPECT_EQ(first["count"], 5);
  EXPECT_EQ(first["limit"], 2);
  EXPECT_EQ(subjects(first), (std::vector<std::string>{"REF0", "REF1"}));
  auto [status2, rest] = page("?offset=2&limit=10");
  EXPECT_EQ(status2, 200);
  EXPECT_EQ(rest["offset"], 2);
  EXPECT_EQ(rest["active"], 3);
  EXPECT_EQ(subjects(rest), (std::vector<std::string>{"REF2", "REF3"}));
  EXPECT_EQ(subjects(page("?offset=4").second), (std::vector<std::string>{"REF4"}));
  EXPECT_EQ(page("?offset=50").second["alarms"].size(), 0u);
  EXPECT_EQ(page("?offset=50").second["offset"], 5);
  // The live push carries the first page.
  EXPECT_EQ(subjects(state->snapshot_json()["alarms"]), (std::vector<std::string>{"REF0", "REF1"}));
  for (const char* bad : {"?limit=0", "?offset=-2", "?limit=two", "?offset="}) {
    const auto [code, body] = page(bad);
    EXPECT_EQ(code, 400) << bad;
    EXPECT_NE(body.value("error", std::string()).find("whole number"), std::string::npos) << bad;
  }
  http.stop();
}

TEST_F(DashboardApi, SiteEstimatesAccuracyAlarms) {
  const auto site = get("/api/site");
  ASSERT_FALSE(site.is_null());
  EXPECT_EQ(site["name"], "http-test");
  EXPECT_EQ(site["readers"].size(), 2u);
  EXPECT_EQ(site["reference_tags"][1]["position"]["x"], 3.0);
  EXPECT_EQ(site["bounds"]["max_x"], 4.0);
  EXPECT_EQ(site["bounds"]["max_y"], 3.0);

  auto est = get("/api/estimates");
  EXPECT_EQ(est["count"], 0);
  EXPECT_TRUE(est["data_age_s"].is_null());
  EXPECT_EQ(est["not_yet_estimated"], json::array({"T1", "T2"}));

  state->add_estimate("T1", 10, Vec3(2, 1, 0), {"A", "B"});  // truth (2, 2) from the site
  state->add_estimate("T1", 20, Vec3(2.3, 2.4, 0), {"B", "A"});
  state->add_estimate("T2", 20, Vec3(1, 1, 0), {"A"}, Vec3(1, 4, 0), 1.25);  // truth, radius
  est = get("/api/estimates");
  ASSERT_EQ(est["count"], 2);
  EXPECT_EQ(est["latest_t_s"], 20.0);
  EXPECT_FALSE(est["data_age_s"].is_null());
  const auto& t1 = est["tags"][0];
  EXPECT_EQ(t1["tag_id"], "T1");
  EXPECT_EQ(t1["kind"], "tracking");
  EXPECT_EQ(t1["neighbors"], json::array({"B", "A"}));
  EXPECT_NEAR(t1["error_m"].get<double>(), 0.5, 1e-12);
  EXPECT_EQ(t1["track"].size(), 2u);
  // Track points as drawn, to the millimetre, oldest first.
  EXPECT_EQ(t1["track"][0], json::array({2.0, 1.0, 0.0}));
  EXPECT_EQ(t1["track"][1], json::array({2.3, 2.4, 0.0}));
  EXPECT_EQ(t1["truth"]["y"], 2.0);
  EXPECT_NEAR(est["tags"][1]["error_m"].get<double>(), 3.0, 1e-12);
  EXPECT_TRUE(t1["estimated_error_m"].is_null());  // the algorithm gave none
  EXPECT_EQ(est["tags"][1]["estimated_error_m"], 1.25);

  auto acc = get("/api/accuracy");
  EXPECT_EQ(acc["recent"]["count"], 3);
  EXPECT_NEAR(acc["recent"]["max_m"].get<double>(), 3.0, 1e-12);
  EXPECT_EQ(acc["cdf"]["tracking"].size(), 3u);
  EXPECT_EQ(acc["cdf"]["tracking"][2][1], 1.0);
  state->set_reference_errors({{"A", 0.4}, {"B", 0.9}}, 20);
  ErrorStats loo;
  loo.count = 2;
  loo.p90_m = 0.85;
  state->set_accuracy("reference-loo", loo, 20);
  acc = get("/api/accuracy");
  EXPECT_EQ(acc["scopes"]["reference-loo"]["p90_m"], 0.85);
  EXPECT_EQ(acc["cdf"]["reference_loo"].size(), 2u);

  // A neighbour the site does not list (another locator's virtual reference)
  // is shown by its name too.
  state->add_estimate("T2", 21, Vec3(1, 1.5, 0), {"virtual-7", "A"}, Vec3(1, 4, 0));
  EXPECT_EQ(get("/api/estimates")["tags"][1]["neighbors"], json::array({"virtual-7", "A"}));

  EXPECT_EQ(get("/api/alarms")["active"], 0);
  Alarm a;
  a.kind = AlarmKind::ReaderSilent;
  a.subject = "R2";
  a.active = true;
  a.raised_s = 90;
  a.value = 95;
  a.limit = 60;
  a.message = "reader R2 not heard for 95.0 s (limit 60.0 s)";
  state->set_alarms({a});
  const auto alarms = get("/api/alarms");
  EXPECT_EQ(alarms["active"], 1);
  EXPECT_EQ(alarms["alarms"][0]["kind"], "reader_silent");
  EXPECT_EQ(alarms["alarms"][0]["subject"], "R2");
  EXPECT_TRUE(alarms["alarms"][0]["cleared_s"].is_null());
}

TEST_F(DashboardApi, StaticFilesAreBuiltIn) {
  httplib::Client client("127.0.0.1", port);
  auto page = client.Get("/");
  ASSERT_TRUE(page);
  EXPECT_EQ(page->status, 200);
  EXPECT_NE(page->body.find("<svg id=\"map\""), std::string::npos);
  EXPECT_EQ(page->body.find("http://"), std::string::npos);  // nothing from the internet
  EXPECT_EQ(page->body.find("https://"), std::string::npos);
  auto js = client.Get("/app.js");
  ASSERT_TRUE(js);
  EXPECT_EQ(js->get_header_value("Content-Type"), "text/javascript; charset=utf-8");
  EXPECT_NE(js->body.find("EventSource"), std::string::npos);
  auto css = client.Get("/style.css");
  ASSERT_TRUE(css);
  EXPECT_EQ(css->status, 200);
}

TEST_F(DashboardApi, LiveStreamPushesSnapshotsAndEndsOnStop) {
  std::mutex mutex;
  std::condition_variable arrived;
  std::string received;
  std::size_t snapshots = 0;
  std::atomic<bool> stop_reading{false};
  std::thread reader([&] {
    httplib::Client client("127.0.0.1", port);
    client.set_read_timeout(30, 0);
    client.Get("/api/events", [&](const char* data, std::size_t n) {
      std::lock_guard lock(mutex);
      received.append(data, n);
      snapshots = 0;
      for (auto pos = received.find("event: snapshot"); pos != std::string::npos;
           pos = received.find("event: snapshot", pos + 1))
        ++snapshots;
      arrived.notify_all();
      // Keep-alive comments arrive every second or so, so this is checked.
      return snapshots < 2 && !stop_reading;
    });
  });
  {
    std::unique_lock lock(mutex);
    // The current state is sent at once; the bounds only stop a hang.
    arrived.wait_for(lock, std::chrono::seconds(30), [&] { return snapshots >= 1; });
    ASSERT_GE(snapshots, 1u) << received;
  }
  state->add_estimate("T2", 5, Vec3(3, 2, 0), {"B"});
  {
    std::unique_lock lock(mutex);
    arrived.wait_for(lock, std::chrono::seconds(30), [&] { return snapshots >= 2; });
  }
  stop_reading = true;
  reader.join();
  ASSERT_GE(snapshots, 2u) << received;
  const auto first = received.find("event: snapshot");
  const auto second = received.find("event: snapshot", first + 1);
  const auto data = received.find("data: ", second);
  const auto end = received.find("\n\n", data);
  const auto snapshot = json::parse(received.substr(data + 6, end - data - 6));
  EXPECT_EQ(snapshot["estimates"]["tags"][0]["tag_id"], "T2");

  // A client still connected does not keep the server from stopping.
  std::thread lingering([&] {
    httplib::Client client("127.0.0.1", port);
    client.Get("/api/events", [&](const char*, std::size_t) { return true; });
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  http->stop();
  lingering.join();
  EXPECT_TRUE(state->closed());
}

}  // namespace
}  // namespace landmarc::obs
