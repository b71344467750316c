// Publishes the warehouse stream on landmarc/locations as a locator would,
// at a set rate, for the hub's service-level benchmark (hub_throughput.py):
// TAGS tags (pallet-000000, ...), each reporting every 7.8 s on average
// (+-10 % at random), UPDATES samples in event-time order, RATE samples per
// second of wall time (event time runs at the same speed, RATE / the
// stream's own 12,821/s times faster than real time for 100,000 tags).
//
// usage: hub_stream_publisher DOMAIN TAGS UPDATES RATE
// Waits for one matched reader, publishes, waits for acknowledgements, and
// prints "published N in S s". Exit 0 on success, 1 on failure, 2 on bad usage.

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <queue>
#include <random>
#include <string>
#include <thread>
#include <vector>

#include "landmarc.h"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarcPubSubTypes.h"

int main(int argc, char** argv) {
  namespace ldds = landmarc::dds;
  using Clock = std::chrono::steady_clock;
  if (argc != 5) {
    std::fprintf(stderr, "usage: %s DOMAIN TAGS UPDATES RATE\n", argv[0]);
    return 2;
  }
  const int tags = std::atoi(argv[2]);
  const long long updates = std::atoll(argv[3]);
  const double rate = std::atof(argv[4]);
  if (tags < 1 || updates < 1 || !(rate > 0)) {
    std::fprintf(stderr, "%s: TAGS, UPDATES and RATE must be positive\n", argv[0]);
    return 2;
  }
  try {
    ldds::load_qos_profiles("");
    ldds::Node node({std::atoi(argv[1]), "hub-stream-publisher", "shm"});
    auto writer = node.writer<landmarc::LocationEstimatePubSubType>(ldds::kLocations);
    const auto deadline = Clock::now() + std::chrono::seconds(30);
    while (writer.matched() < 1 && Clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    if (writer.matched() < 1) {
      std::fprintf(stderr, "hub_stream_publisher: no reader matched\n");
      return 1;
    }
    // Event time runs at the publishing speed: RATE samples per wall second.
    const double period_ns = 7.8e9;
    const double speed = rate / (tags / 7.8);
    std::mt19937_64 rng(2024);
    std::uniform_real_distribution<double> ux(0, 300), uy(0, 200), step(-0.8, 0.8),
        jitter(0.9, 1.1);
    std::vector<std::string> ids;
    std::vector<double> x, y;
    using Due = std::pair<double, int>;
    std::priority_queue<Due, std::vector<Due>, std::greater<>> due;
    for (int t = 0; t < tags; ++t) {
      char buf[32];
      std::snprintf(buf, sizeof buf, "pallet-%06d", t);
      ids.emplace_back(buf);
      x.push_back(ux(rng));
      y.push_back(uy(rng));
      due.push({std::uniform_real_distribution<double>(0, period_ns)(rng), t});
    }
    const auto start_ns =
        static_cast<double>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                std::chrono::system_clock::now().time_since_epoch())
                                .count());
    landmarc::LocationEstimate e;
    e.locator_id("bench-locator");
    e.algorithm("landmarc");
    const auto t0 = Clock::now();
    for (long long n = 0; n < updates; ++n) {
      auto [ev, t] = due.top();
      due.pop();
      due.push({ev + period_ns * jitter(rng), t});
      // Not ahead of the wall clock (scaled by speed).
      const auto due_at = t0 + std::chrono::nanoseconds(static_cast<long long>(ev / speed));
      if (due_at > Clock::now()) std::this_thread::sleep_until(due_at);
      x[t] += step(rng);
      y[t] += step(rng);
      e.tag_id(ids[t]);
      e.position().x(x[t]);
      e.position().y(y[t]);
      e.position().z(1.2);
      e.stamp_ns(static_cast<unsigned long long>(start_ns + ev));
      if (!writer.write(e)) {
        std::fprintf(stderr, "hub_stream_publisher: write %lld failed\n", n);
        return 1;
      }
    }
    const double seconds = std::chrono::duration<double>(Clock::now() - t0).count();
    writer.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(30, 0));
    std::printf("published %lld in %.3f s\n", updates, seconds);
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "hub_stream_publisher: %s\n", ex.what());
    return 1;
  }
  return 0;
}
