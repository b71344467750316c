#pragma once
// Once-a-second heartbeat of a service on landmarc/internal/health, so that
// `landmarc up` (and later a dashboard) can show what is alive and how busy.

#include <chrono>
#include <string>

#include "landmarc/dds/node.hpp"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::dds {

class HealthPublisher {
 public:
  HealthPublisher(Node& node, std::string role, std::string id);
  // Publishes when a second has passed since the last heartbeat (or `force`).
  void maybe_publish(std::uint64_t processed, std::uint64_t rejected, const std::string& status,
                     bool force = false);

 private:
  Writer<bus::Heartbeat> writer_;
  bus::Heartbeat sample_;
  std::chrono::steady_clock::time_point started_, last_;
  bool write_failed_ = false;
};

// Unsigned event-time nanoseconds of a time in seconds (negative: 0).
std::uint64_t to_stamp_ns(double time_s);

}  // namespace landmarc::dds
