// What one write on landmarc/locations costs a locator with TAGS tags, as a
// function of how many DataWriters it splits its tags over. Fast DDS 2.9
// keeps a writer's history in one vector: a KEEP_LAST 1 instance replaced by
// the next window's estimate is searched for and erased from it, and each
// matched reader's list of unacknowledged changes shifts the same way, so a
// write costs time in proportion to the writer's history.
//
// usage: bench_locations_writers DOMAIN TAGS WINDOWS SUBSCRIBERS TRANSPORT WRITERS...
// For each WRITERS count (e.g. 1 2 4 8) a fresh topic: one participant
// (TRANSPORT udp as the locator by default, or shm) writes WINDOWS windows of TAGS estimates, tag t
// on writer t mod WRITERS (as even as the locator's own spread), to SUBSCRIBERS participants that
// take everything on their own threads
// (as the monitor, the hub and a table do). Prints one line per count: microseconds per write of
// the last window, the mean over all windows, and whether every subscriber got every estimate. Exit
// 0 when all did, 1 on a loss or a DDS failure, 2 on bad usage.

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "landmarc.h"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarcPubSubTypes.h"

namespace {

namespace ldds = landmarc::dds;
using Clock = std::chrono::steady_clock;

struct Subscriber {
  std::unique_ptr<ldds::Node> node;
  ldds::Reader<landmarc::LocationEstimate> reader;
  std::atomic<long long> taken{0};
  std::atomic<bool> stop{false};
  std::thread thread;
};

// Returns false on a loss.
bool run(int domain, int tags, int windows, int subscribers, const std::string& transport,
         int writers) {
  const std::string topic = "bench/locations/" + std::to_string(writers);
  const ldds::TopicSpec spec{topic, "locations_writer", "locations_reader"};
  ldds::Node publisher({domain, "bench-locator", transport});
  std::vector<ldds::Writer<landmarc::LocationEstimate>> out;
  for (int w = 0; w < writers; ++w)
    out.push_back(publisher.writer<landmarc::LocationEstimatePubSubType>(spec));
  std::vector<std::unique_ptr<Subscriber>> subs;
  for (int s = 0; s < subscribers; ++s) {
    auto sub = std::make_unique<Subscriber>();
    sub->node = std::make_unique<ldds::Node>(
        ldds::NodeOptions{domain, "bench-subscriber-" + std::to_string(s), "shm"});
    sub->reader = sub->node->reader<landmarc::LocationEstimatePubSubType>(spec);
    Subscriber* raw = sub.get();
    sub->thread = std::thread([raw] {
      while (!raw->stop.load()) {
        const auto n = raw->reader.drain([](const auto&, const auto&) {});
        raw->taken.fetch_add(static_cast<long long>(n));
        if (n == 0) std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
    });
    subs.push_back(std::move(sub));
  }
  const auto deadline = Clock::now() + std::chrono::seconds(30);
  for (auto& w : out)
    while (w.matched() < subscribers && Clock::now() < deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
  std::vector<std::string> ids;
  for (int t = 0; t < tags; ++t) {
    char buf[32];
    std::snprintf(buf, sizeof buf, "pallet-%06d", t);
    ids.emplace_back(buf);
  }
  landmarc::LocationEstimate e;
  e.locator_id("bench-locator");
  e.algorithm("landmarc");
  double total_s = 0, last_s = 0;
  bool ok = true;
  for (int k = 0; k < windows && ok; ++k) {
    const auto t0 = Clock::now();
    for (int t = 0; t < tags; ++t) {
      e.tag_id(ids[static_cast<std::size_t>(t)]);
      e.position().x(0.01 * t);
      e.position().y(k);
      e.stamp_ns(static_cast<unsigned long long>(k + 1) * 1'000'000'000ull);
      if (!out[static_cast<std::size_t>(t % writers)].write(e)) {
        std::fprintf(stderr, "bench_locations_writers: write failed\n");
        ok = false;
        break;
      }
    }
    last_s = std::chrono::duration<double>(Clock::now() - t0).count();
    total_s += last_s;
    // As the locator does between windows: the subscribers take the window
    // before the next replaces it (one sample per tag in the writer).
    for (auto& w : out) w.get()->wait_for_acknowledgments(eprosima::fastrtps::Duration_t(60, 0));
    std::fprintf(stderr, "  %d writer(s): window %d of %d, %.3f s\n", writers, k + 1, windows,
                 last_s);
  }
  const long long want = static_cast<long long>(tags) * windows;
  const auto drain_deadline = Clock::now() + std::chrono::seconds(30);
  for (auto& s : subs)
    while (s->taken.load() < want && Clock::now() < drain_deadline)
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
  long long least = want;
  for (auto& s : subs) {
    least = std::min(least, s->taken.load());
    s->stop = true;
    s->thread.join();
  }
  std::printf(
      "%s, %d writer(s): %.1f us per write in the last window, %.1f us mean over %d "
      "windows, %lld of %lld taken by every subscriber\n",
      transport.c_str(), writers, 1e6 * last_s / tags,
      1e6 * total_s / (static_cast<double>(tags) * windows), windows, least, want);
  std::fflush(stdout);
  return ok && least == want;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 7) {
    std::fprintf(stderr, "usage: %s DOMAIN TAGS WINDOWS SUBSCRIBERS TRANSPORT WRITERS...\n",
                 argv[0]);
    return 2;
  }
  const int domain = std::atoi(argv[1]);
  const int tags = std::atoi(argv[2]);
  const int windows = std::atoi(argv[3]);
  const int subscribers = std::atoi(argv[4]);
  const std::string transport = argv[5];
  std::vector<int> counts;
  for (int i = 6; i < argc; ++i) counts.push_back(std::atoi(argv[i]));
  if (transport != "udp" && transport != "shm") {
    std::fprintf(stderr, "%s: TRANSPORT must be udp or shm\n", argv[0]);
    return 2;
  }
  if (tags < 1 || windows < 1 || subscribers < 1) {
    std::fprintf(stderr, "%s: TAGS, WINDOWS and SUBSCRIBERS must be positive\n", argv[0]);
    return 2;
  }
  for (int c : counts)
    if (c < 1) {
      std::fprintf(stderr, "%s: every WRITERS count must be positive\n", argv[0]);
      return 2;
    }
  try {
    ldds::load_qos_profiles("");
    bool all = true;
    for (int c : counts) all = run(domain, tags, windows, subscribers, transport, c) && all;
    return all ? 0 : 1;
  } catch (const std::exception& ex) {
    std::fprintf(stderr, "bench_locations_writers: %s\n", ex.what());
    return 1;
  }
}
