#include "landmarc/dds/health.hpp"

#include <spdlog/spdlog.h>

#include <cmath>

#include "landmarc/dds/service.hpp"

namespace landmarc::dds {

HealthPublisher::HealthPublisher(Node& node, std::string role, std::string id)
    : writer_(node.writer<bus::HeartbeatPubSubType>(kHealth)),
      started_(std::chrono::steady_clock::now()),
      last_(started_ - std::chrono::seconds(2)) {
  sample_.role(role);
  sample_.service_id(id);
}

void HealthPublisher::maybe_publish(std::uint64_t processed, std::uint64_t rejected,
                                    const std::string& status, bool force) {
  const auto now = std::chrono::steady_clock::now();
  if (!force && now - last_ < std::chrono::seconds(1)) return;
  last_ = now;
  sample_.stamp_ns(wall_ns());
  sample_.uptime_ms(static_cast<std::uint64_t>(
      std::chrono::duration_cast<std::chrono::milliseconds>(now - started_).count()));
  sample_.processed(processed);
  sample_.rejected(rejected);
  sample_.status(status.substr(0, 255));
  if (!writer_.write(sample_) && !write_failed_) {
    write_failed_ = true;  // said once; the next heartbeat tries again
    spdlog::warn("heartbeat on {} not written", kHealth.topic);
  }
}

std::uint64_t to_stamp_ns(double time_s) {
  if (!(time_s > 0)) return 0;
  return static_cast<std::uint64_t>(std::llround(time_s * 1e9));
}

}  // namespace landmarc::dds
