#pragma once
// "Up but producing nothing" is a failure a health check must see: a
// service's output counter that has not grown for longer than the site needs
// turns /healthz to 503. Pure and clock-free (the caller passes the time), so
// it is tested without sleeping.

#include <cstdint>
#include <mutex>
#include <optional>
#include <string>

namespace landmarc::obs {

class OutputWatch {
 public:
  // `what` names the output in the reason ("estimates out"); a timeout of 0
  // or less never reports a stall.
  OutputWatch(std::string what, double timeout_s, std::int64_t start_ns);

  // Feeds the counter's current value at `now_ns`; returns the reason when it
  // has not grown for longer than the timeout, else nothing.
  std::optional<std::string> check(std::uint64_t value, std::int64_t now_ns);

  double timeout_s() const { return timeout_s_; }

 private:
  std::string what_;
  double timeout_s_;
  std::mutex mutex_;  // /healthz runs on several HTTP worker threads
  std::uint64_t last_value_ = 0;
  std::int64_t last_change_ns_;
};

}  // namespace landmarc::obs
