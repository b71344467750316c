#pragma once

#include <signal.h>
// What every LANDMARC service process shares: the common command-line flags
// (--domain, --site, --qos-profiles, --transport, --id, --log-level), logging,
// signal handling (SIGTERM/SIGINT stop the service gracefully) and the exit
// codes 0 = ok, 1 = runtime failure, 2 = bad usage or configuration.

#include <atomic>
#include <chrono>
#include <cstdint>
#include <functional>
#include <mutex>
#include <stdexcept>
#include <string>
#include <vector>

#include "landmarc/exit_codes.hpp"

// Declared only: CLI11 is header-only and costs seconds per translation unit
// that includes it; the .cpp files that register options include it.
namespace CLI {
class App;
}  // namespace CLI

namespace landmarc::dds {

using landmarc::kExitFailure;
using landmarc::kExitOk;
using landmarc::kExitUsage;

struct CommonOptions {
  int domain = 0;  // default: LANDMARC_DOMAIN_ID, else 0
  std::string site;
  std::string qos_profiles;
  std::string transport = "shm";
  std::string id;  // instance id; default <role>-<pid>
  std::string log_level = "info";
  // Seconds the DDS teardown may take once the service has stopped; then
  // the process exits with its code at once (run_service). With the stop's
  // own waits for acknowledgements (2-4 s at most, by service) this keeps
  // SIGTERM to exit inside the 10 s Docker and most supervisors allow.
  double exit_timeout_s = 5;
};

// Registers the common flags on `app`; `site_required` for services that
// cannot run without a site.
void add_common_options(CLI::App& app, CommonOptions& options, bool site_required = true);

class StopSource;

// A callback registered with StopSource::on_stop, removed when this goes out
// of scope: a callback never outlives what it captures.
class [[nodiscard]] StopRegistration {
 public:
  StopRegistration() = default;
  StopRegistration(StopRegistration&& other) noexcept;
  StopRegistration& operator=(StopRegistration&& other) noexcept;
  StopRegistration(const StopRegistration&) = delete;
  StopRegistration& operator=(const StopRegistration&) = delete;
  ~StopRegistration() { reset(); }
  void reset();

 private:
  friend class StopSource;
  StopRegistration(StopSource* source, std::uint64_t id) : source_(source), id_(id) {}
  StopSource* source_ = nullptr;
  std::uint64_t id_ = 0;
};

// Stop requests from signals or from the service itself; callbacks run on
// the signal thread and must only flip flags or trigger conditions.
class StopSource {
 public:
  // Runs `callback` on the first stop request (at once if it was made).
  StopRegistration on_stop(std::function<void()> callback);
  void request_stop();
  bool stop_requested() const { return stopped_; }
  std::size_t callbacks() const;
  // The service has stopped with `exit_code` and is tearing its entities
  // down; run_service exits with that code if the teardown outlasts
  // --exit-timeout.
  void teardown_started(int exit_code);
  // Since when (CLOCK_MONOTONIC ns, 0: not yet) and with which code.
  std::uint64_t teardown_since_ns() const { return teardown_since_ns_; }
  int teardown_exit_code() const { return teardown_code_; }

 private:
  friend class StopRegistration;
  void remove(std::uint64_t id);
  mutable std::mutex mutex_;
  std::vector<std::pair<std::uint64_t, std::function<void()>>> callbacks_;
  std::uint64_t next_id_ = 1;
  std::atomic<bool> stopped_{false};
  std::atomic<int> teardown_code_{0};
  std::atomic<std::uint64_t> teardown_since_ns_{0};
};

// Blocks SIGINT and SIGTERM in the calling thread and in every thread it
// starts afterwards (so call it before any DDS entity exists); returns the
// set, for sigtimedwait.
sigset_t block_stop_signals();

// Parses argv into `app`, sets up logging named `role`, blocks SIGTERM and
// SIGINT in every thread and turns them into `stop.request_stop()`, then runs
// `body`. Maps exceptions to exit codes (CLI errors, ConfigError,
// SiteError, CsvError -> 2; anything else -> 1).
int run_service(CLI::App& app, int argc, char** argv, const std::string& role,
                CommonOptions& options, const std::function<int(StopSource&)>& body);

// Clocks carried in samples: wall time for humans, CLOCK_MONOTONIC for
// latency across processes of one host.
std::uint64_t wall_ns();
std::uint64_t monotonic_ns();

// Peak resident set size of this process in KiB (VmHWM), 0 if unknown.
std::uint64_t peak_rss_kib();

}  // namespace landmarc::dds
