// landmarc up: the whole system on this machine, each service its own
// process, supervised, with a live table of estimates (CONTRACT 7).
#include <fmt/format.h>
#include <signal.h>
#include <spdlog/spdlog.h>
#include <unistd.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <thread>

#include "commands.hpp"
#include "landmarc.h"
#include "landmarc/cli_checks.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarc/process.hpp"
#include "landmarc/site.hpp"
#include "landmarcPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

#ifndef LANDMARC_SITES_DIR
#define LANDMARC_SITES_DIR "deploy/sites"
#endif

namespace landmarc::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct Child {
  std::string name;  // landmarc-gateway, ...
  std::vector<std::string> args;
  fs::path log;
  process::Child proc;
  int restarts = 0;
  bool done = false;  // exited 0 on its own (end of a replay): not restarted
  Clock::time_point restart_at{};
  Clock::duration backoff = std::chrono::seconds(1);
  process::ExitStatus last_status;  // of the last exit
};

// DDS threads run already, so the process library's fork-safe spawn.
void spawn(Child& c) {
  process::SpawnOptions o;
  o.argv = {find_service(c.name)};
  o.argv.insert(o.argv.end(), c.args.begin(), c.args.end());
  o.log = c.log.string();
  // Own process group: a terminal Ctrl-C reaches `up` only, which then
  // stops the services in order. If `up` dies, the services follow.
  o.new_process_group = true;
  o.parent_death_signal = SIGTERM;
  c.proc = process::Child(o);
}

std::string last_line(const fs::path& log) {
  std::ifstream f(log);
  std::string line, last;
  while (std::getline(f, line))
    if (!line.empty()) last = line;
  return last;
}

// Frees the shared-memory segments a killed participant left behind; says
// so when that fails (the successor runs on UDP either way).
void clean_shared_memory() {
  try {
    const auto status = process::run({"fastdds", "shm", "clean"}, "/dev/null");
    if (!status.exited() || status.code != 0)
      std::printf("landmarc up: 'fastdds shm clean' %s\n", status.describe().c_str());
  } catch (const process::SpawnError& e) {
    std::printf("landmarc up: shared memory not cleaned: %s\n", e.what());
  }
}

// Switches a child's --transport to udp; false if it already was.
bool use_udp(std::vector<std::string>& args) {
  for (std::size_t i = 0; i + 1 < args.size(); ++i)
    if (args[i] == "--transport" && args[i + 1] != "udp") {
      args[i + 1] = "udp";
      return true;
    }
  return false;
}

// Stops children in pipeline order (sources first so that nothing is lost
// in between), SIGTERM then SIGKILL after a grace period.
void stop_all(std::vector<Child>& children) {
  for (auto& c : children) {
    if (!c.proc.running()) continue;
    c.proc.signal(SIGTERM);
    if (!c.proc.wait_for(std::chrono::seconds(5))) {
      std::fprintf(stderr, "landmarc up: %s did not stop in 5 s, killing it\n", c.name.c_str());
      c.proc.stop(std::chrono::seconds(0));
    }
  }
}

struct Row {
  LocationEstimate estimate;
  Clock::time_point received;
};

}  // namespace

Action add_up_command(CLI::App& root) {
  struct Options {
    std::string site, readings, qos_profiles, transport, log_dir, window_mode = "tumbling";
    std::string source, mqtt_url, id_map;
    std::string hub_db = "landmarc-hub.sqlite";
    bool no_hub = false;
    std::vector<std::string> mqtt_subscribe;
    std::optional<double> window, speed;
    std::optional<int> http_port;
    double run_for = 0;
    int domain = 0;
    bool plain = false, standby_aggregator = false;
    std::uint64_t seed = 1;
  };
  auto o = std::make_shared<Options>();
  if (const char* env = std::getenv("LANDMARC_DOMAIN_ID"); env && *env) o->domain = std::atoi(env);
  auto* cmd = root.add_subcommand("up", kUpDescription);
  cmd->add_option("--site", o->site,
                  "Site file (default: deploy/sites/paper-standard.json, the paper's testbed)");
  cmd->add_option("--readings", o->readings,
                  "Replay this readings CSV instead of simulating the site");
  cmd->add_option("--source", o->source,
                  "Where detections come from: sim (default), replay (with --readings) or mqtt "
                  "(real readers through an MQTT broker, --mqtt-url)")
      ->check(CLI::IsMember({"sim", "replay", "mqtt"}));
  cmd->add_option("--mqtt-url", o->mqtt_url, "mqtt: the broker, mqtt://HOST[:PORT]");
  cmd->add_option("--mqtt-subscribe", o->mqtt_subscribe,
                  "mqtt: FILTER=FORMAT (repeatable; default 'espresense/devices/#=espresense')");
  cmd->add_option("--id-map", o->id_map,
                  "mqtt: external_id,site_id lines mapping node names and MACs to the site's ids");
  cmd->add_option("--speed", o->speed,
                  "Simulated (or replayed) clock as a multiple of real time (default: 60 for "
                  "the simulator, so a 4-minute power-level scan takes 4 s; 1 for a replay)")
      ->check(cli_checks::Positive);
  cmd->add_option("--window", o->window,
                  "Window length in seconds (default: one power-level scan cycle, or 15 s "
                  "for RSSI sites)")
      ->check(cli_checks::Positive);
  cmd->add_option("--window-mode", o->window_mode, "tumbling or sliding")
      ->capture_default_str()
      ->check(CLI::IsMember({"tumbling", "sliding"}));
  cmd->add_option("--domain", o->domain, "DDS domain (default: LANDMARC_DOMAIN_ID, else 0)")
      ->check(CLI::Range(0, 232));
  cmd->add_option("--qos-profiles", o->qos_profiles, "Fast DDS XML profiles for every service");
  cmd->add_option("--transport", o->transport,
                  "shm or udp for every service (default: each service's own, udp for the "
                  "locator and shm for the others)")
      ->check(CLI::IsMember({"shm", "udp"}));
  cmd->add_option("--seed", o->seed, "Simulator seed")->capture_default_str();
  cmd->add_option("--log-dir", o->log_dir,
                  "Where the services' logs go (default: a new folder under /tmp)");
  cmd->add_option("--run-for", o->run_for, "Stop after this many seconds (default: until Ctrl-C)")
      ->check(cli_checks::NonNegative);
  cmd->add_option("--http-port", o->http_port,
                  "Base port of the services' HTTP endpoints: dashboard and monitor on P, "
                  "gateway P+1, aggregator P+2, locator P+3, hub P+4; 0 = each on a free port "
                  "(default: the monitor on 8080, the hub on 8081, the others off)")
      ->check(CLI::Range(0, 65532));
  cmd->add_flag("--no-hub", o->no_hub, "Do not start the location hub (docs/hub.md)");
  cmd->add_option("--hub-db", o->hub_db, "The location hub's history store (its --db)")
      ->capture_default_str();
  cmd->add_flag("--standby-aggregator", o->standby_aggregator,
                "Run a second, hot-standby aggregator: a crashed or paused aggregator then "
                "loses no window (tumbling windows; README \"Hot-standby aggregator\")");
  cmd->add_flag("--plain", o->plain,
                "Print the table every few seconds instead of redrawing the screen");

  return [o]() -> int {
    if (o->site.empty()) {
      o->site = "deploy/sites/paper-standard.json";
      if (!fs::exists(o->site)) o->site = std::string(LANDMARC_SITES_DIR) + "/paper-standard.json";
    }
    Site site = load_site(o->site);
    const bool replay = !o->readings.empty();
    const bool mqtt = o->source == "mqtt";
    if (replay && !o->source.empty() && o->source != "replay")
      throw UsageError(fmt::format("--readings is a replay; not with --source {}", o->source));
    if (o->source == "replay" && !replay) throw UsageError("--source replay needs --readings");
    if (mqtt != !o->mqtt_url.empty())
      throw UsageError("--source mqtt and --mqtt-url are given together");
    if (!mqtt && (!o->mqtt_subscribe.empty() || !o->id_map.empty()))
      throw UsageError("--mqtt-subscribe and --id-map are used with --source mqtt");
    if (o->standby_aggregator && o->window_mode != "tumbling")
      throw UsageError("--standby-aggregator needs tumbling windows");
    if (replay && !fs::is_regular_file(o->readings))
      throw UsageError(fmt::format("--readings: '{}' does not exist", o->readings));
    const double speed = o->speed.value_or(replay || mqtt ? 1.0 : 60.0);
    double window = 15;
    if (site.signal == SignalKind::PowerLevel) {
      const double dwell =
          site.simulation.has_range_dwell_s() ? site.simulation.range_dwell_s() : 30.0;
      const int ranges = site.simulation.range_thresholds_dbm_size()
                             ? site.simulation.range_thresholds_dbm_size()
                             : 8;
      window = dwell * ranges;
    }
    window = o->window.value_or(window);
    if (o->log_dir.empty())
      o->log_dir = (fs::temp_directory_path() / fmt::format("landmarc-up-{}", ::getpid())).string();
    fs::create_directories(o->log_dir);

    const std::string domain = std::to_string(o->domain);
    std::vector<std::string> common{"--site", fs::absolute(o->site).string(), "--domain", domain};
    if (!o->qos_profiles.empty()) {
      common.push_back("--qos-profiles");
      common.push_back(fs::absolute(o->qos_profiles).string());
    }
    // Each service's own transport unless --transport says otherwise; always
    // explicit so that a restart after a crash can switch it (see below).
    auto with = [&](std::vector<std::string> extra, const char* transport = "shm") {
      extra.insert(extra.begin(), common.begin(), common.end());
      extra.insert(extra.end(), {"--transport", o->transport.empty() ? transport : o->transport});
      return extra;
    };
    const std::string w = fmt::format("{}", window);
    const std::string speed_text = fmt::format("{}", speed);
    // Stop order = this order: the source first, the monitor last.
    std::vector<Child> children;
    auto add_child = [&](std::string name, std::vector<std::string> args) {
      Child c;
      c.name = std::move(name);
      c.args = std::move(args);
      c.log = fs::path(o->log_dir) / (c.name.substr(9) + ".log");
      children.push_back(std::move(c));
    };
    if (mqtt) {
      std::vector<std::string> args{"--id",       "gateway",   "--source",       "mqtt",
                                    "--mqtt-url", o->mqtt_url, "--wait-readers", "2"};
      if (o->mqtt_subscribe.empty()) o->mqtt_subscribe.push_back("espresense/devices/#=espresense");
      for (const auto& s : o->mqtt_subscribe) args.insert(args.end(), {"--mqtt-subscribe", s});
      if (!o->id_map.empty())
        args.insert(args.end(), {"--id-map", fs::absolute(o->id_map).string()});
      add_child("landmarc-gateway", with(args));
    } else if (replay)
      add_child("landmarc-gateway",
                with({"--id", "gateway", "--source", "replay", "--readings",
                      fs::absolute(o->readings).string(), "--speed", speed_text, "--wait-readers",
                      "2"}));  // aggregator and monitor read readings
    else
      add_child("landmarc-gateway",
                with({"--id", "gateway", "--source", "sim", "--speed", speed_text, "--seed",
                      std::to_string(o->seed), "--wait-readers", "2",
                      // A restarted gateway goes on with the site clock.
                      "--clock-origin", fmt::format("{:.3f}", dds::wall_ns() / 1e9)}));
    std::vector<std::string> aggregator_args{"--id", "aggregator",    "--window",
                                             w,      "--window-mode", o->window_mode};
    if (o->standby_aggregator) {
      // One run for both: they publish the same windows under the same
      // numbers, and a locator uses each window once, from either.
      const std::string run = std::to_string(dds::wall_ns());
      aggregator_args.insert(aggregator_args.end(), {"--run-id", run});
      for (std::size_t i = 0; i + 1 < children.front().args.size(); ++i)
        if (children.front().args[i] == "--wait-readers") children.front().args[i + 1] = "3";
      add_child("landmarc-aggregator", with(aggregator_args));
      add_child("landmarc-aggregator", with({"--id", "aggregator-standby", "--window", w,
                                             "--window-mode", o->window_mode, "--run-id", run}));
      children.back().log = fs::path(o->log_dir) / "aggregator-standby.log";
    } else {
      add_child("landmarc-aggregator", with(aggregator_args));
    }
    add_child("landmarc-locator", with({"--id", "locator-1"}, dds::kLocatorTransport));
    std::vector<std::string> monitor_args{"--id", "monitor"};
    if (o->window_mode == "tumbling") {
      monitor_args.push_back("--window");
      monitor_args.push_back(w);
    }
    add_child("landmarc-monitor", with(monitor_args, dds::kMonitorTransport));
    if (!o->no_hub) {
      const bool url = o->hub_db.find("://") != std::string::npos;
      std::vector<std::string> hub_args{"--id", "hub", "--db",
                                        url ? o->hub_db : fs::absolute(o->hub_db).string()};
      // The dashboard (the monitor's port) reads the hub's API from the browser.
      const int dashboard = o->http_port.value_or(8080);
      if (dashboard == 0)
        hub_args.insert(hub_args.end(), {"--cors-origin", "*"});
      else
        for (const char* host : {"localhost", "127.0.0.1"})
          hub_args.insert(hub_args.end(),
                          {"--cors-origin", fmt::format("http://{}:{}", host, dashboard)});
      add_child("landmarc-hub", with(hub_args));
    }
    if (o->http_port) {
      const std::map<std::string, int> offset{{"landmarc-monitor", 0},
                                              {"landmarc-gateway", 1},
                                              {"landmarc-aggregator", 2},
                                              {"landmarc-locator", 3},
                                              {"landmarc-hub", 4}};
      for (auto& c : children) {
        // The standby aggregator on a free port: P+2 is the primary's.
        const bool standby = c.log.filename() == "aggregator-standby.log";
        c.args.insert(
            c.args.end(),
            {"--http-port",
             std::to_string(*o->http_port && !standby ? *o->http_port + offset.at(c.name) : 0)});
      }
    }

    // Signals are taken synchronously in the loop below.
    const sigset_t signals = dds::block_stop_signals();

    dds::load_qos_profiles(o->qos_profiles);
    dds::Node node({o->domain, "landmarc-up", o->transport.empty() ? "shm" : o->transport});
    auto locations = node.reader<LocationEstimatePubSubType>(dds::kLocations);
    auto accuracy = node.reader<AccuracyReportPubSubType>(dds::kAccuracy);
    auto health = node.reader<bus::HeartbeatPubSubType>(dds::kHealth);
    auto truth = node.reader<bus::TruthPositionPubSubType>(dds::kTruth);

    for (auto& c : children) spawn(c);
    const bool tty = ::isatty(STDOUT_FILENO) && !o->plain;
    std::printf(
        "landmarc up: site '%s' (%s, %zu readers, %zu reference, %zu tracking tags) on "
        "DDS domain %d\n",
        site.name.c_str(), std::string(to_string(site.signal)).c_str(), site.reader_count(),
        site.reference_tags.size(), site.tracking_tags.size(), o->domain);
    std::printf(
        "  %s, %s windows of %g s; service logs in %s\n",
        mqtt     ? fmt::format("readers through MQTT at {}", o->mqtt_url).c_str()
        : replay ? fmt::format("replaying {} at {}x real time", o->readings, speed).c_str()
                 : fmt::format("SIMULATED clock running {}x faster than real time", speed).c_str(),
        o->window_mode.c_str(), window, o->log_dir.c_str());
    std::fflush(stdout);

    std::map<std::string, Row> rows;
    std::map<std::string, AccuracyReport> reports;
    std::map<std::string, std::pair<bus::Heartbeat, Clock::time_point>> beats;
    std::map<std::string, Vec3> truth_now;
    for (const auto& t : site.tracking_tags)
      if (t.position) truth_now[t.id] = *t.position;
    std::uint64_t estimates = 0;
    const auto started = Clock::now();
    auto last_draw = started - std::chrono::seconds(10);
    int exit_code = kExitOk;
    bool running = true;
    while (running) {
      timespec tick{0, 100'000'000};
      const int sig = sigtimedwait(&signals, nullptr, &tick);
      if (sig == SIGINT || sig == SIGTERM) {
        std::printf("\nlandmarc up: %s, stopping the services\n",
                    sig == SIGINT ? "Ctrl-C" : "SIGTERM");
        break;
      }
      if (o->run_for > 0 && Clock::now() - started > std::chrono::duration<double>(o->run_for))
        break;
      // A bounded take per reader and round, so that a stream faster than
      // the table (100,000 truth positions a second on the warehouse) cannot
      // keep this loop from signals, --run-for and supervision.
      constexpr std::size_t kPerRound = 50'000;
      locations.drain(
          [&](const LocationEstimate& e, const auto&) {
            rows[e.tag_id().to_string()] = {e, Clock::now()};
            ++estimates;
          },
          kPerRound);
      accuracy.drain(
          [&](const AccuracyReport& r, const auto&) { reports[r.scope().to_string()] = r; },
          kPerRound);
      health.drain(
          [&](const bus::Heartbeat& h, const auto&) {
            beats[h.role().to_string()] = {h, Clock::now()};
          },
          kPerRound);
      truth.drain(
          [&](const bus::TruthPosition& t, const auto&) {
            truth_now[t.tag_id().to_string()] = Vec3(t.x(), t.y(), t.z());
          },
          kPerRound);

      // Supervision: a crashed service is restarted with back-off; one that
      // rejects its configuration (exit 2) is not, since it would fail again.
      for (auto& c : children) {
        if (c.proc.running()) {
          const auto ended = c.proc.try_wait();
          if (!ended) continue;
          const process::ExitStatus status = *ended;
          if (status.exited() && status.code == 0) {
            c.done = true;
            std::printf("\nlandmarc up: %s finished\n", c.name.c_str());
            continue;
          }
          c.last_status = status;
          std::printf("\nlandmarc up: %s %s: %s\n", c.name.c_str(), status.describe().c_str(),
                      last_line(c.log).c_str());
          if (status.exited() && status.code == kExitUsage) {
            std::printf("landmarc up: %s rejected its configuration; see %s\n", c.name.c_str(),
                        c.log.c_str());
            exit_code = kExitUsage;
            running = false;
            break;
          }
          c.restart_at = Clock::now() + c.backoff;
          std::printf("landmarc up: restarting %s in %.0f s\n", c.name.c_str(),
                      std::chrono::duration<double>(c.backoff).count());
          c.backoff = std::min<Clock::duration>(c.backoff * 2, std::chrono::seconds(30));
        } else if (!c.done && Clock::now() >= c.restart_at) {
          ++c.restarts;
          // A crashed participant leaves its shared-memory port behind, and
          // Fast DDS 2.9 peers keep writing into it: a successor that reopens
          // that port would hear nothing. So the successor runs on UDP only
          // (and the dead segments are freed).
          if (!c.last_status.exited()) {
            clean_shared_memory();
            if (use_udp(c.args))
              std::printf("landmarc up: %s restarts on UDP only after a crash\n", c.name.c_str());
          }
          try {
            spawn(c);
          } catch (const process::SpawnError& e) {
            std::printf("landmarc up: %s; retrying in %.0f s\n", e.what(),
                        std::chrono::duration<double>(c.backoff).count());
            c.restart_at = Clock::now() + c.backoff;
          }
        }
      }
      std::fflush(stdout);

      const auto now = Clock::now();
      if (now - last_draw < std::chrono::seconds(tty ? 1 : 5)) continue;
      last_draw = now;
      std::string out;
      if (tty) out += "\033[H\033[2J";
      out += fmt::format("landmarc up - site '{}', {} - Ctrl-C stops everything\n", site.name,
                         mqtt     ? fmt::format("MQTT at {}", o->mqtt_url)
                         : replay ? fmt::format("replay at {}x", speed)
                                  : fmt::format("SIMULATED clock {}x real time", speed));
      out += fmt::format("{:<12} {:>9} {:>9} {:>9} {:>7}  {}\n", "tag", "x (m)", "y (m)",
                         "error (m)", "age (s)", "neighbours");
      std::size_t shown = 0;
      for (const auto& [tag, row] : rows) {
        if (++shown > 40) {
          out += fmt::format("... and {} more tags\n", rows.size() - 40);
          break;
        }
        const auto& p = row.estimate.position();
        std::string err = "-";
        if (auto t = truth_now.find(tag); t != truth_now.end())
          err = fmt::format("{:.2f}", (Vec3(p.x(), p.y(), p.z()) - t->second).norm());
        std::string nb;
        for (const auto& n : row.estimate.neighbors()) {
          if (!nb.empty()) nb += ',';
          nb += n.to_string();
        }
        out += fmt::format("{:<12} {:>9.2f} {:>9.2f} {:>9} {:>7.1f}  {}\n", tag, p.x(), p.y(), err,
                           std::chrono::duration<double>(now - row.received).count(), nb);
      }
      if (rows.empty())
        out += fmt::format(
            "(no estimates yet: the first window closes after {} s of site time, "
            "about {:.0f} s from start)\n",
            window, window / speed + 1);
      std::string health_line;
      for (const auto& c : children) {
        std::string state = c.done ? "done" : c.proc.running() ? "up" : "restarting";
        const std::string role = c.name.substr(9);
        if (auto b = beats.find(role); b != beats.end() && c.proc.running() &&
                                       now - b->second.second > std::chrono::seconds(3))
          state = "silent";
        health_line += fmt::format("{} {}{}  ", role, state,
                                   c.restarts ? fmt::format(" ({} restarts)", c.restarts) : "");
      }
      out += fmt::format("services: {}\n", health_line);
      std::string acc = "accuracy: none yet";
      if (auto a = reports.find("all"); a != reports.end())
        acc = fmt::format("accuracy: {} estimates, mean {:.2f} m, p90 {:.2f} m", a->second.count(),
                          a->second.mean_m(), a->second.p90_m());
      if (auto a = reports.find("reference-loo"); a != reports.end())
        acc += fmt::format("; reference leave-one-out mean {:.2f} m", a->second.mean_m());
      out += fmt::format("{}; {} estimates received, up {:.0f} s\n", acc, estimates,
                         std::chrono::duration<double>(now - started).count());
      std::fputs(out.c_str(), stdout);
      std::fflush(stdout);
    }
    stop_all(children);
    std::printf("landmarc up: all services stopped; logs in %s\n", o->log_dir.c_str());
    return exit_code;
  };
}

}  // namespace landmarc::cli
