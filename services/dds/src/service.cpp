#include "landmarc/dds/service.hpp"

#include <fmt/format.h>
#include <malloc.h>
#include <pthread.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <unistd.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <csignal>
#include <cstdlib>
#include <ctime>
#include <fstream>
#include <iostream>
#include <thread>
#include <utility>

#include "landmarc/cli_checks.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/site.hpp"

namespace landmarc::dds {

namespace {

// glibc gives each thread that allocates its own arena (up to 8 per core);
// a service's samples are allocated on Fast DDS's threads and freed by its
// worker, which leaves every arena part-used and the process holding memory
// it has freed. Two arenas keep it near its working set (README, "Memory").
// The mmap threshold is left dynamic: Fast DDS grows its per-reader change
// lists one element at a time, and a fixed low threshold turned each of
// those copies into a fresh mapping (the simulator's start took minutes).
void limit_allocator_retention() { mallopt(M_ARENA_MAX, 2); }

// Even so, memory freed in the middle of an arena stays resident until
// malloc_trim: under `landmarc up` on the warehouse the simulating gateway
// held 500 MB to 1.1 GB of RSS for a heap that peaked at 344 MB, and one
// malloc_trim(0) brought it from 504 to 244 MB. So the service host trims
// every kTrimPeriod (each call holds an arena's lock for a few milliseconds).
constexpr std::uint64_t kTrimPeriodNs = 10'000'000'000ull;
void return_freed_memory() { malloc_trim(0); }

}  // namespace

void add_common_options(CLI::App& app, CommonOptions& o, bool site_required) {
  if (const char* env = std::getenv("LANDMARC_DOMAIN_ID"); env && *env) {
    char* end = nullptr;
    const long d = std::strtol(env, &end, 10);
    if (*end != '\0' || d < 0 || d > 232) {
      std::cerr << "LANDMARC_DOMAIN_ID='" << env << "' is not a domain id 0..232\n";
      std::exit(kExitUsage);
    }
    o.domain = static_cast<int>(d);
  }
  app.add_option("--domain", o.domain, "DDS domain id (default: LANDMARC_DOMAIN_ID, else 0)")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  auto* site = app.add_option("--site", o.site, "Site file (JSON; see the README, \"Site file\")");
  if (site_required) site->required();
  app.add_option("--qos-profiles", o.qos_profiles,
                 "Fast DDS XML profiles file (default: FASTRTPS_DEFAULT_PROFILES_FILE, else "
                 "deploy/qos/landmarc_qos.xml)");
  app.add_option("--transport", o.transport,
                 "shm: shared memory + UDP (one host); udp: UDP only (containers)")
      ->capture_default_str()
      ->check(CLI::IsMember({"shm", "udp"}));
  app.add_option("--id", o.id, "Instance id carried in samples and heartbeats");
  cli_checks::add_log_level(app, o.log_level);
  app.add_option("--exit-timeout", o.exit_timeout_s,
                 "Seconds the DDS teardown may take after the service stopped; then the "
                 "process exits with its code at once")
      ->capture_default_str()
      ->check(CLI::Range(0.1, 3600.0));
}

StopRegistration::StopRegistration(StopRegistration&& other) noexcept
    : source_(std::exchange(other.source_, nullptr)), id_(other.id_) {}

StopRegistration& StopRegistration::operator=(StopRegistration&& other) noexcept {
  if (this != &other) {
    reset();
    source_ = std::exchange(other.source_, nullptr);
    id_ = other.id_;
  }
  return *this;
}

void StopRegistration::reset() {
  if (source_) source_->remove(id_);
  source_ = nullptr;
}

StopRegistration StopSource::on_stop(std::function<void()> callback) {
  std::lock_guard lock(mutex_);
  const std::uint64_t id = next_id_++;
  callbacks_.emplace_back(id, std::move(callback));
  if (stopped_) callbacks_.back().second();
  return StopRegistration(this, id);
}

// Under the lock, so that a callback being removed is not running: after
// remove() returns, it never runs again.
void StopSource::remove(std::uint64_t id) {
  std::lock_guard lock(mutex_);
  std::erase_if(callbacks_, [id](const auto& c) { return c.first == id; });
}

std::size_t StopSource::callbacks() const {
  std::lock_guard lock(mutex_);
  return callbacks_.size();
}

void StopSource::teardown_started(int exit_code) {
  teardown_code_ = exit_code;
  teardown_since_ns_ = std::max<std::uint64_t>(1, monotonic_ns());
}

void StopSource::request_stop() {
  std::lock_guard lock(mutex_);
  if (stopped_.exchange(true)) return;
  for (auto& [id, cb] : callbacks_) cb();
}

sigset_t block_stop_signals() {
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGTERM);
  sigaddset(&signals, SIGINT);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  return signals;
}

int run_service(CLI::App& app, int argc, char** argv, const std::string& role,
                CommonOptions& options, const std::function<int(StopSource&)>& body) {
  if (const auto done = cli_checks::parse(app, argc, argv)) return *done;
  limit_allocator_retention();
  if (options.id.empty()) options.id = fmt::format("{}-{}", role, ::getpid());
  auto logger = spdlog::stderr_color_mt(app.get_name());
  spdlog::set_default_logger(logger);
  spdlog::set_pattern(fmt::format("%H:%M:%S.%e %^%l%$ [{}] %v", options.id));
  spdlog::set_level(spdlog::level::from_str(options.log_level));

  // Every thread created from here on inherits the blocked mask, so the
  // signals reach only the waiting thread below.
  const sigset_t signals = block_stop_signals();
  StopSource stop;
  std::atomic<bool> finished{false};
  const auto exit_timeout_ns = static_cast<std::uint64_t>(options.exit_timeout_s * 1e9);
  std::thread signal_thread([&] {
    auto next_trim = monotonic_ns() + kTrimPeriodNs;
    while (!finished) {
      if (monotonic_ns() >= next_trim) {
        return_freed_memory();
        next_trim = monotonic_ns() + kTrimPeriodNs;
      }
      timespec timeout{0, 200'000'000};
      const int sig = sigtimedwait(&signals, nullptr, &timeout);
      if (sig == SIGTERM || sig == SIGINT) {
        spdlog::info("{} received, stopping", sig == SIGTERM ? "SIGTERM" : "SIGINT");
        stop.request_stop();
      }
      // Fast DDS can take minutes to delete a reliable writer of many
      // instances while a subscriber lags (each heartbeat walks the
      // writer's history under the lock its deletion needs). Everything
      // the service had to say was said and acknowledged (or given up on,
      // bounded) before teardown_started; subscribers drop this
      // participant after its lease.
      const auto since = stop.teardown_since_ns();
      if (since != 0 && !finished && monotonic_ns() - since > exit_timeout_ns) {
        spdlog::warn("DDS teardown took more than {} s (--exit-timeout); exiting with code {} now",
                     options.exit_timeout_s, stop.teardown_exit_code());
        spdlog::shutdown();
        std::_Exit(stop.teardown_exit_code());
      }
    }
  });

  int code = kExitFailure;
  try {
    code = body(stop);
  } catch (const ConfigError& e) {
    spdlog::error("{}", e.what());
    code = kExitUsage;
  } catch (const landmarc::SiteError& e) {
    spdlog::error("{}", e.what());
    code = kExitUsage;
  } catch (const landmarc::CsvError& e) {
    spdlog::error("{}", e.what());
    code = kExitUsage;
  } catch (const CLI::Error& e) {
    spdlog::error("{}", e.what());
    code = kExitUsage;
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    code = kExitFailure;
  }
  finished = true;
  signal_thread.join();
  spdlog::shutdown();
  return code;
}

std::uint64_t wall_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return static_cast<std::uint64_t>(ts.tv_sec) * 1000000000ull +
         static_cast<std::uint64_t>(ts.tv_nsec);
}

std::uint64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<std::uint64_t>(ts.tv_sec) * 1000000000ull +
         static_cast<std::uint64_t>(ts.tv_nsec);
}

std::uint64_t peak_rss_kib() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::strtoull(line.c_str() + 6, nullptr, 10);
  return 0;
}

}  // namespace landmarc::dds
