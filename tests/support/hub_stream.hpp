#pragma once
// A deterministic warehouse-like stream for the history store tests and
// benchmark: tags walking a site, fixes in event-time order, batched as the
// hub writes them, and the answers a store must give, computed directly.

#include <algorithm>
#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "landmarc/hub/model.hpp"

namespace landmarc::hub::testing {

inline std::string tag_name(int i) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "tag-%06d", i);
  return buf;
}

// `tags` tags, each reporting every `period_s` (phases spread), for
// `duration_s`; fixes ordered by event time. Coordinates are arbitrary
// doubles so round trips are checked bit for bit.
inline std::vector<LocationRecord> make_stream(int tags, double period_s, double duration_s,
                                               std::uint32_t seed = 1,
                                               std::int64_t start_ns = 1'700'000'000'000'000'000) {
  std::mt19937_64 rng(seed);
  std::uniform_real_distribution<double> pos(0.0, 120.0), step(-0.7, 0.7), acc(0.3, 3.0);
  std::vector<LocationRecord> out;
  const auto per_tag = static_cast<int>(duration_s / period_s);
  out.reserve(static_cast<std::size_t>(tags) * per_tag);
  const auto period_ns = static_cast<std::int64_t>(period_s * 1e9);
  std::vector<double> x(tags), y(tags);
  std::vector<std::int64_t> phase(tags);
  for (int t = 0; t < tags; ++t) {
    x[t] = pos(rng);
    y[t] = pos(rng);
    phase[t] = static_cast<std::int64_t>(rng() % static_cast<std::uint64_t>(period_ns));
  }
  for (int k = 0; k < per_tag; ++k) {
    for (int t = 0; t < tags; ++t) {
      x[t] += step(rng);
      y[t] += step(rng);
      LocationRecord r;
      r.tag_id = tag_name(t);
      r.x = x[t];
      r.y = y[t];
      r.z = 1.0 + 0.01 * (t % 7);
      r.event_ns = start_ns + k * period_ns + phase[t];
      r.received_ns = r.event_ns + 2'000'000 + static_cast<std::int64_t>(rng() % 1'000'000);
      r.accuracy_m = acc(rng);
      r.provider_id = t % 2 ? "locator-a" : "locator-b";
      r.algorithm = "landmarc";
      out.push_back(std::move(r));
    }
  }
  std::stable_sort(out.begin(), out.end(), [](const LocationRecord& a, const LocationRecord& b) {
    return a.event_ns < b.event_ns;
  });
  return out;
}

inline std::vector<LocationRecord> expected_track(const std::vector<LocationRecord>& stream,
                                                  const std::string& tag, std::int64_t from,
                                                  std::int64_t to, std::size_t limit) {
  std::vector<LocationRecord> out;
  for (const auto& r : stream) {
    if (r.tag_id == tag && r.event_ns >= from && r.event_ns <= to) out.push_back(r);
  }
  std::stable_sort(out.begin(), out.end(), [](const LocationRecord& a, const LocationRecord& b) {
    return a.event_ns < b.event_ns;
  });
  if (out.size() > limit) out.resize(limit);
  return out;
}

inline std::vector<LocationRecord> expected_at_instant(const std::vector<LocationRecord>& stream,
                                                       std::int64_t at, std::int64_t max_age) {
  std::map<std::string, LocationRecord> newest;
  for (const auto& r : stream) {
    if (r.event_ns > at || r.event_ns < at - max_age) continue;
    auto it = newest.find(r.tag_id);
    if (it == newest.end() || it->second.event_ns < r.event_ns) newest[r.tag_id] = r;
  }
  std::vector<LocationRecord> out;
  for (auto& [_, r] : newest) out.push_back(r);
  return out;
}

inline bool same_location(const LocationRecord& a, const LocationRecord& b) {
  return a.tag_id == b.tag_id && a.x == b.x && a.y == b.y && a.z == b.z &&
         a.event_ns == b.event_ns && a.received_ns == b.received_ns &&
         a.accuracy_m == b.accuracy_m && a.provider_id == b.provider_id &&
         a.algorithm == b.algorithm;
}

inline bool same_event(const FenceEventRecord& a, const FenceEventRecord& b) {
  return a.zone_id == b.zone_id && a.tag_id == b.tag_id && a.kind == b.kind &&
         a.event_ns == b.event_ns && a.x == b.x && a.y == b.y && a.z == b.z;
}

}  // namespace landmarc::hub::testing
