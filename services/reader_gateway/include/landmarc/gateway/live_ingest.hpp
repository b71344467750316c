#pragma once
// The checks every network source (TCP, MQTT, HTTP) applies to a decoded
// detection before it is published, and the counting and logging of what
// fails them. Bounding event time against the receive clock is what keeps a
// single client from moving the aggregator's event-time watermark.

#include <cstdint>
#include <mutex>
#include <set>
#include <string>
#include <string_view>

#include "landmarc/gateway/counters.hpp"
#include "landmarc/gateway/ingest.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/site.hpp"

namespace landmarc::gateway {

// Where accepted detections go: the DDS batcher in the gateway, a vector in
// tests.
class DetectionSink {
 public:
  virtual ~DetectionSink() = default;
  virtual void add(std::uint32_t reader, std::string_view tag, double value, double time_s) = 0;
};

class LiveIngest {
 public:
  static constexpr int kLoggedPerCause = 5;
  static constexpr std::size_t kLoggedUnknownIds = 1024;

  // `max_clock_skew_s`: how far (either way) an event time may be from the
  // receive time.
  LiveIngest(const Site& site, GatewayCounters& counters, double max_clock_skew_s);

  // Range and clock checks; None when `d` may be published.
  Reject check(const RawDetection& d, double receive_s) const;
  // check(), then into `sink` or counted and logged as a reject from `peer`.
  bool admit(const RawDetection& d, double receive_s, std::string_view peer, DetectionSink& sink);
  // Counts a reject and logs the first few of each cause; an unknown id is
  // logged once per id. Everything a client sent is escaped for the log.
  void reject(std::string_view peer, Reject r, std::string_view unknown_id = {},
              std::string_view detail = {});

  const Site& site() const { return site_; }
  double max_clock_skew_s() const { return max_skew_s_; }

 private:
  const Site& site_;
  GatewayCounters& counters_;
  double max_skew_s_;
  ValueRange range_;
  std::mutex log_mutex_;  // the HTTP source calls from several threads
  int logged_[static_cast<int>(Reject::kCount)] = {};
  std::set<std::string> unknown_logged_;
};

}  // namespace landmarc::gateway
