// Publishes LocationEstimates with known positions on landmarc/locations, as
// a locator would, for the hub tests: one line of FIXES_CSV
// (tag_id,x,y,z,stamp_s) per sample, in file order, each acknowledged by
// every matched reader before the next, so none is replaced in the
// KEEP_LAST 1 writer history (nor in a reader's KEEP_LAST history before its
// service took it). Acknowledgements follow heartbeats: at the locators'
// period (50 ms) 2,000 fixes took 100 s, so this writer beats every 2 ms.
// A line `accuracy,SCOPE,P90_M` publishes an AccuracyReport on
// landmarc/accuracy instead, as the monitor would, acknowledged before the
// next line too.
//
// usage: fix_publisher DOMAIN FIXES_CSV [READERS]
// Waits for READERS (default 1) matched readers first. Exit 0 when all were
// published and acknowledged, 1 otherwise, 2 on bad usage.

#include <chrono>
#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

#include "landmarc.h"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarcPubSubTypes.h"

int main(int argc, char** argv) {
  namespace ldds = landmarc::dds;
  using eprosima::fastrtps::types::ReturnCode_t;
  using landmarc::LocationEstimate;
  using landmarc::LocationEstimatePubSubType;
  if (argc < 3 || argc > 4) {
    std::fprintf(stderr, "usage: %s DOMAIN FIXES_CSV [READERS]\n", argv[0]);
    return 2;
  }
  const int readers = argc == 4 ? std::atoi(argv[3]) : 1;
  std::ifstream in(argv[2]);
  if (!in) {
    std::fprintf(stderr, "%s: cannot open\n", argv[2]);
    return 2;
  }
  try {
    ldds::load_qos_profiles("");
    ldds::Node node({std::atoi(argv[1]), "fix-publisher", "shm"});
    auto writer = node.writer<LocationEstimatePubSubType>(
        ldds::kLocations, [](eprosima::fastdds::dds::DataWriterQos& qos) {
          qos.reliable_writer_qos().times.heartbeatPeriod =
              eprosima::fastrtps::Duration_t(0, 2'000'000);
        });
    auto accuracy_writer = node.writer<landmarc::AccuracyReportPubSubType>(
        ldds::kAccuracy, [](eprosima::fastdds::dds::DataWriterQos& qos) {
          qos.reliable_writer_qos().times.heartbeatPeriod =
              eprosima::fastrtps::Duration_t(0, 2'000'000);
        });
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (writer.matched() < readers && std::chrono::steady_clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (writer.matched() < readers) {
      std::fprintf(stderr, "fix_publisher: %d of %d readers matched\n", writer.matched(), readers);
      return 1;
    }
    LocationEstimate e;
    e.locator_id("test-locator");
    e.algorithm("landmarc");
    std::string line;
    int n = 0;
    while (std::getline(in, line)) {
      if (line.empty() || line[0] == '#') continue;
      std::stringstream ss(line);
      std::string tag, field;
      if (line.rfind("accuracy,", 0) == 0) {
        while (accuracy_writer.matched() < readers && std::chrono::steady_clock::now() < deadline)
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        landmarc::AccuracyReport a;
        std::getline(ss, field, ',');
        std::getline(ss, field, ',');
        a.scope(field);
        std::getline(ss, field, ',');
        a.p90_m(std::stod(field));
        a.count(1);
        if (!accuracy_writer.write(a) ||
            accuracy_writer.get()->wait_for_acknowledgments(
                eprosima::fastrtps::Duration_t(10, 0)) != ReturnCode_t::RETCODE_OK) {
          std::fprintf(stderr, "fix_publisher: accuracy line not acknowledged\n");
          return 1;
        }
        continue;
      }
      double v[4];
      std::getline(ss, tag, ',');
      for (double& x : v) {
        std::getline(ss, field, ',');
        x = std::stod(field);
      }
      e.tag_id(tag);
      e.position().x(v[0]);
      e.position().y(v[1]);
      e.position().z(v[2]);
      e.stamp_ns(static_cast<unsigned long long>(v[3] * 1e9));
      if (!writer.write(e)) {
        std::fprintf(stderr, "fix_publisher: write %d failed\n", n);
        return 1;
      }
      if (writer.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(10, 0)) !=
          ReturnCode_t::RETCODE_OK) {
        std::fprintf(stderr, "fix_publisher: fix %d not acknowledged\n", n);
        return 1;
      }
      ++n;
    }
    std::fprintf(stderr, "fix_publisher: %d fixes published\n", n);
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "fix_publisher: %s\n", ex.what());
    return 1;
  }
  return 0;
}
