#pragma once
// The gateway's /metrics as the MQTT and HTTP ingest tests read them.

#include <fmt/format.h>

#include <chrono>
#include <string>
#include <thread>

#include "tcp_support.hpp"

namespace landmarc::test {

// The value of one series, or -1 when it is not there.
inline double metric(int port, const std::string& series) {
  const auto text = http_get(port, "/metrics");
  const auto at = text.find("\n" + series + " ");
  if (at == std::string::npos) return -1;
  return std::stod(text.substr(at + series.size() + 2));
}

inline double wait_metric(int port, const std::string& series, double expected) {
  double v = -1;
  for (int i = 0; i < 200 && (v = metric(port, series)) != expected; ++i)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  return v;
}

inline std::string rejected(const std::string& cause) {
  return fmt::format(R"(landmarc_detections_rejected_total{{service="gateway",cause="{}"}})",
                     cause);
}

inline std::string refused(const std::string& cause) {
  return fmt::format(R"(landmarc_connections_rejected_total{{service="gateway",cause="{}"}})",
                     cause);
}

}  // namespace landmarc::test
