// The simulating gateway as a process on its own domain. Killed with
// SIGKILL and started again the way `landmarc up` restarts it, it goes on
// with the site clock: its first detections are not older than the last ones
// of the killed gateway, so the aggregator takes them instead of dropping
// them as late. Its ground truth is sent for a still tag once and for a
// moving tag every --truth-period. Fed by it, an aggregator whose locators
// stop taking counts what it gives up and still stops cleanly.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>
#include <map>
#include <set>
#include <thread>

#include <fastdds/dds/domain/DomainParticipantFactory.hpp>

#include "gateway_probe.hpp"
#include "ingest_metrics.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/site.hpp"
#include "landmarc_internalPubSubTypes.h"
#include "pipeline_support.hpp"
#include "tcp_support.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;

TEST(GatewayRestart, ASimulatedClockGoesOnAfterKill9) {
  const fs::path dir = fs::temp_directory_path() / fmt::format("gateway-restart-{}", ::getpid());
  fs::create_directories(dir);
  const int domain = own_domain();
  ReadingsProbe probe(domain);
  const double origin = static_cast<double>(dds::wall_ns()) / 1e9;
  // `landmarc up` restarts a killed service on UDP: the dead one's
  // shared-memory port stays behind (docs/services.md).
  auto start = [&](const char* log, const char* transport) {
    return Process(
        service("landmarc-gateway"),
        {"--site", LANDMARC_SITES_DIR "/paper-standard-rssi.json", "--domain",
         std::to_string(domain), "--id", "gw", "--qos-profiles", LANDMARC_QOS_FILE, "--source",
         "sim", "--speed", "50", "--clock-origin", fmt::format("{:.3f}", origin), "--transport",
         transport, "--log-level", "debug"},
        dir / log);
  };
  auto first = start("first.log", "shm");
  const auto got = probe.wait_for("gw", 200, 60).size();
  ASSERT_GE(got, 200u) << first.log();
  ::kill(first.pid(), SIGKILL);
  first.wait(std::chrono::seconds(10));
  // What the first one published, all of it.
  probe.wait_for("gw", got + 1000000, 1);
  const auto before = probe.times("gw").size();
  const double last = *std::max_element(probe.times("gw").begin(), probe.times("gw").end());
  auto second = start("second.log", "udp");
  probe.wait_for("gw", before + 200, 60);
  const auto& times = probe.times("gw");
  ASSERT_GT(times.size(), before + 50) << second.log();
  const double first_after =
      *std::min_element(times.begin() + static_cast<long>(before), times.end());
  EXPECT_GE(first_after, last) << second.log();
  second.stop();
  fs::remove_all(dir);
}

// 20 s of site time at 10x, truth every second: 21 rounds, on a site of 12
// tracking tags (8 of them walking), more than Fast DDS's default of 10
// instances. A subscriber that was there from the start gets every tag's
// truth: a still tag's exactly once (the topic is TRANSIENT_LOCAL, so a
// later one would still get it), a moving tag's again and again. The writer
// keeps the newest sample per tag (KEEP_LAST 1), so on a loaded machine a
// slow subscriber may see fewer than every round of a moving tag.
TEST(GatewayTruth, StillTagsOnceMovingTagsEveryPeriod) {
  const fs::path dir = fs::temp_directory_path() / fmt::format("gateway-truth-{}", ::getpid());
  fs::create_directories(dir);
  const int domain = own_domain();
  const std::string site_path = LANDMARC_SITES_DIR "/warehouse-walk.json";
  const Site site = load_site(site_path);
  std::set<std::string> moving, still;
  for (const auto& t : site.tracking_tags) (t.path.empty() ? still : moving).insert(t.id);
  ASSERT_FALSE(moving.empty());
  ASSERT_FALSE(still.empty());
  ASSERT_GT(site.tracking_tags.size(), 10u);

  (void)dds::load_qos_profiles(LANDMARC_QOS_FILE);
  dds::Node node(dds::NodeOptions{domain, "truth-test", "shm"});
  auto truth = node.reader<bus::TruthPositionPubSubType>(dds::kTruth);
  // The gateway waits for a readings subscriber: this one.
  ReadingsProbe probe(domain);
  Process gateway(service("landmarc-gateway"),
                  {"--site", site_path, "--domain", std::to_string(domain), "--id", "gw",
                   "--qos-profiles", LANDMARC_QOS_FILE, "--source", "sim", "--speed", "10",
                   "--duration", "20", "--truth-period", "1"},
                  dir / "gw.log");
  std::map<std::string, std::size_t> samples;
  auto take = [&] {
    truth.drain(
        [&](const bus::TruthPosition& t, const auto&) { ++samples[t.tag_id().to_string()]; });
  };
  std::optional<int> status;
  while (!(status = gateway.wait(std::chrono::milliseconds(20)))) take();
  ASSERT_EQ(status, std::optional<int>(0)) << gateway.log();
  // The last samples are in flight or in the reader's history.
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
  while (std::chrono::steady_clock::now() < deadline) {
    take();
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  for (const auto& id : still) EXPECT_EQ(samples[id], 1u) << id;
  for (const auto& id : moving) EXPECT_GE(samples[id], 3u) << id;
  EXPECT_EQ(samples.size(), site.tracking_tags.size());
  fs::remove_all(dir);
}

// A locator that is alive but takes nothing (here a reader whose history
// holds one signals sample and is never read): the aggregator's signals
// writer fills, waits its blocking time for each further sample and then
// gives it up. Each refusal is logged, counted on /metrics and in the stop
// line; the aggregator itself goes on and stops cleanly.
TEST(AggregatorBackPressure, RefusedSignalsAreCountedAndLogged) {
  const fs::path dir = fs::temp_directory_path() / fmt::format("aggregator-refused-{}", ::getpid());
  fs::create_directories(dir);
  const int domain = own_domain();
  const std::string site_path = LANDMARC_SITES_DIR "/paper-standard.json";
  (void)dds::load_qos_profiles(LANDMARC_QOS_FILE);
  const std::string stalled_profile = R"(<?xml version="1.0" encoding="UTF-8" ?>
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"><profiles>
  <data_reader profile_name="stalled_signals_reader">
    <topic>
      <historyQos><kind>KEEP_ALL</kind></historyQos>
      <resourceLimitsQos><max_samples>1</max_samples><max_instances>1</max_instances>
        <max_samples_per_instance>1</max_samples_per_instance><allocated_samples>1</allocated_samples></resourceLimitsQos>
    </topic>
    <qos><reliability><kind>RELIABLE</kind></reliability><durability><kind>VOLATILE</kind></durability></qos>
  </data_reader>
</profiles></dds>)";
  ASSERT_EQ(
      eprosima::fastdds::dds::DomainParticipantFactory::get_instance()->load_XML_profiles_string(
          stalled_profile.c_str(), stalled_profile.size()),
      eprosima::fastrtps::types::ReturnCode_t::RETCODE_OK);
  dds::Node node(dds::NodeOptions{domain, "stalled-locator", "shm"});
  // Held, never read: it is the locator that takes nothing.
  [[maybe_unused]] const auto stalled = node.reader<bus::TrackingSignalsPubSubType>(
      dds::kSignals.with_reader_profile("stalled_signals_reader"));
  const int port = free_port();
  const auto common = [&](const std::string& id) {
    return std::vector<std::string>{"--site", site_path, "--domain",       std::to_string(domain),
                                    "--id",   id,        "--qos-profiles", LANDMARC_QOS_FILE};
  };
  auto agg_args = common("agg");
  for (const char* a : {"--tags-per-sample", "1", "--http-port"}) agg_args.push_back(a);
  agg_args.push_back(std::to_string(port));
  Process aggregator(service("landmarc-aggregator"), agg_args, dir / "agg.log");
  auto gw_args = common("gw");
  for (const char* a : {"--source", "sim", "--speed", "max"}) gw_args.push_back(a);
  Process gateway(service("landmarc-gateway"), gw_args, dir / "gw.log");
  // One sample per tracking tag and window (8 a window): the writer's 256
  // fill after 32 windows, then each further sample waits 1 s.
  double refused = 0;
  for (int i = 0; i < 600 && refused < 2; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    refused = metric(port, "landmarc_tag_vectors_refused_total{service=\"aggregator\"}");
  }
  EXPECT_GE(refused, 2) << aggregator.log();
  EXPECT_EQ(gateway.stop(), 0) << gateway.log();
  EXPECT_EQ(aggregator.stop(), 0) << aggregator.log();
  const std::string log = aggregator.log();
  EXPECT_NE(log.find("tracking signals not published (locators not keeping up)"), std::string::npos)
      << log;
  EXPECT_EQ(log.find(" 0 refused in "), std::string::npos) << log;
  EXPECT_NE(log.find(" refused in "), std::string::npos) << log;
  fs::remove_all(dir);
}

}  // namespace
}  // namespace landmarc::test
