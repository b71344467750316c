// Test tool: subscribes to landmarc/locations (and optionally
// landmarc/accuracy) and writes what it received as an estimates CSV, so the
// online output can be compared with `landmarc locate`. Stops after
// --expect estimates, or when nothing arrived for --idle seconds, or at
// --timeout (--duration: stop then and succeed). --arrivals logs every
// sample as it arrives (CLOCK_MONOTONIC ns, tag, stamp, locator), for the
// tests that measure gaps in the stream across a failover or a swap.

#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <map>
#include <thread>

#include "landmarc.h"
#include "landmarc/csv.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarcPubSubTypes.h"

using namespace landmarc;
namespace ldds = landmarc::dds;

int main(int argc, char** argv) {
  CLI::App app{"Records landmarc/locations into an estimates CSV", "location_recorder"};
  ldds::CommonOptions common;
  std::string out, accuracy_out;
  std::size_t expect = 0;
  std::string arrivals_out;
  double idle_s = 0, timeout_s = 60, duration_s = 0;
  ldds::add_common_options(app, common, false);
  app.add_option("--out", out, "Estimates CSV to write")->required();
  app.add_option("--accuracy-out", accuracy_out, "Also record landmarc/accuracy (JSON lines)");
  app.add_option("--expect", expect, "Stop after this many distinct (tag, stamp) estimates");
  app.add_option("--idle", idle_s, "Stop when nothing arrived for this many seconds (0: off)");
  app.add_option("--timeout", timeout_s, "Give up after this many seconds")->capture_default_str();
  app.add_option("--duration", duration_s, "Record for this many seconds, then stop and succeed");
  app.add_option("--arrivals", arrivals_out,
                 "Log every sample: mono_ns,tag_id,stamp_ns,locator_id (flushed per sample)");
  return ldds::run_service(app, argc, argv, "recorder", common, [&](ldds::StopSource& stop) {
    ldds::load_qos_profiles(common.qos_profiles);
    ldds::Node node({common.domain, "location_recorder", common.transport});
    auto locations = node.reader<LocationEstimatePubSubType>(ldds::kLocations);
    auto accuracy = node.reader<AccuracyReportPubSubType>(ldds::kAccuracy);
    std::map<std::pair<std::string, std::uint64_t>, Estimate> got;
    std::map<std::string, AccuracyReport> reports;
    std::map<std::string, std::size_t> by_locator;
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    auto last = start;
    std::FILE* arrivals = nullptr;
    if (!arrivals_out.empty()) {
      arrivals = std::fopen(arrivals_out.c_str(), "w");
      if (!arrivals) throw ldds::ConfigError("--arrivals: cannot write " + arrivals_out);
      std::fputs("mono_ns,tag_id,stamp_ns,locator_id\n", arrivals);
      std::fflush(arrivals);
    }
    ldds::Dispatcher dispatcher;
    const auto stop_registration = stop.on_stop([&] { dispatcher.stop(); });
    auto drain = [&] {
      locations.drain([&](const LocationEstimate& e, const auto&) {
        Estimate est;
        est.window_start_s = static_cast<double>(e.stamp_ns()) / 1e9;
        est.tag_id = e.tag_id().to_string();
        est.position = Vec3(e.position().x(), e.position().y(), e.position().z());
        for (const auto& n : e.neighbors()) est.neighbors.push_back(n.to_string());
        got[{est.tag_id, e.stamp_ns()}] = est;
        ++by_locator[e.locator_id().to_string()];
        if (arrivals) {
          std::fprintf(arrivals, "%llu,%s,%llu,%s\n",
                       static_cast<unsigned long long>(ldds::monotonic_ns()), est.tag_id.c_str(),
                       static_cast<unsigned long long>(e.stamp_ns()),
                       e.locator_id().to_string().c_str());
          std::fflush(arrivals);
        }
        last = Clock::now();
      });
      accuracy.drain(
          [&](const AccuracyReport& r, const auto&) { reports[r.scope().to_string()] = r; });
    };
    dispatcher.add(locations.get(), drain);
    dispatcher.add(accuracy.get(), drain);
    bool announced = false;
    dispatcher.run(std::chrono::milliseconds(20), [&] {
      const auto now = Clock::now();
      // Tests start the data source only after this line: estimates written
      // before the match would reach us only as the newest per tag.
      if (!announced && locations.matched() > 0) {
        spdlog::info("matched {} locator(s)", locations.matched());
        announced = true;
      }
      if (duration_s > 0 && now - start > std::chrono::duration<double>(duration_s)) {
        dispatcher.stop();
        return;
      }
      if ((expect && got.size() >= expect) ||
          (idle_s > 0 && !got.empty() && now - last > std::chrono::duration<double>(idle_s)) ||
          now - start > std::chrono::duration<double>(timeout_s))
        dispatcher.stop();
    });
    drain();
    if (arrivals) std::fclose(arrivals);
    std::vector<Estimate> all;
    for (auto& [key, e] : got) all.push_back(e);
    std::sort(all.begin(), all.end(), [](const Estimate& a, const Estimate& b) {
      return std::tie(a.window_start_s, a.tag_id) < std::tie(b.window_start_s, b.tag_id);
    });
    write_estimates(out, all);
    if (!accuracy_out.empty()) {
      std::ofstream f(accuracy_out);
      for (const auto& [scope, r] : reports)
        f << fmt::format(
            "{{\"scope\": \"{}\", \"count\": {}, \"mean_m\": {:.17g}, \"p50_m\": {:.17g}, "
            "\"p90_m\": {:.17g}, \"max_m\": {:.17g}}}\n",
            scope, r.count(), r.mean_m(), r.p50_m(), r.p90_m(), r.max_m());
    }
    for (const auto& [id, n] : by_locator) spdlog::info("{} samples from locator {}", n, id);
    spdlog::info("{} estimates recorded to {}", all.size(), out);
    if (duration_s > 0) return ldds::kExitOk;
    return (expect && got.size() < expect) ? ldds::kExitFailure : ldds::kExitOk;
  });
}
