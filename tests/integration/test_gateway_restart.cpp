// A simulating gateway killed with SIGKILL and started again the way
// `landmarc up` restarts it goes on with the site clock: its first
// detections are not older than the last ones of the killed gateway, so the
// aggregator takes them instead of dropping them as late.

#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <algorithm>

#include "gateway_probe.hpp"
#include "landmarc/dds/service.hpp"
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
  auto start = [&](const char* log) {
    return Process(service("landmarc-gateway"),
                   {"--site", LANDMARC_SITES_DIR "/paper-standard-rssi.json", "--domain",
                    std::to_string(domain), "--id", "gw", "--qos-profiles", LANDMARC_QOS_FILE,
                    "--source", "sim", "--speed", "50", "--clock-origin",
                    fmt::format("{:.3f}", origin), "--log-level", "debug"},
                   dir / log);
  };
  auto first = start("first.log");
  const auto got = probe.wait_for("gw", 200, 60).size();
  ASSERT_GE(got, 200u) << first.log();
  ::kill(first.pid(), SIGKILL);
  first.wait(std::chrono::seconds(10));
  // What the first one published, all of it.
  probe.wait_for("gw", got + 1000000, 1);
  const auto before = probe.times("gw").size();
  const double last = *std::max_element(probe.times("gw").begin(), probe.times("gw").end());
  auto second = start("second.log");
  probe.wait_for("gw", before + 200, 60);
  const auto& times = probe.times("gw");
  ASSERT_GT(times.size(), before + 50) << second.log();
  const double first_after =
      *std::min_element(times.begin() + static_cast<long>(before), times.end());
  EXPECT_GE(first_after, last) << second.log();
  second.stop();
  fs::remove_all(dir);
}

}  // namespace
}  // namespace landmarc::test
