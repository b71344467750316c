// landmarc swap-locator: replaces a running locator with a new instance
// without a gap or a duplicate in landmarc/locations. The new instance
// (landmarc-locator --replace OLD) and the old one agree over DDS on the
// signals sample where the new one takes over (docs/services.md); this
// command starts the new one, watches the location stream as any subscriber
// would, and reports when every tag of the old one comes from the new one
// and the old one has stopped.
#include <fmt/format.h>
#include <signal.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "commands.hpp"
#include "landmarc.h"
#include "landmarc/cli_checks.hpp"
#include "landmarc/dds/node.hpp"
#include "landmarc/dds/service.hpp"
#include "landmarc/dds/topics.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/process.hpp"
#include "landmarc/site.hpp"
#include "landmarcPubSubTypes.h"
#include "landmarc_internalPubSubTypes.h"

namespace landmarc::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

struct TagTrace {
  std::string last_locator;
  Clock::time_point last_arrival{};
  double largest_gap_s = 0;  // between consecutive samples after the new one started
  bool from_new = false;
};

}  // namespace

Action add_swap_locator_command(CLI::App& root) {
  struct Options {
    std::string site, old_id, new_id, qos_profiles, transport = dds::kLocatorTransport, shard, log;
    std::optional<int> strength;
    int domain = 0;
    double timeout_s = 60;
    std::vector<std::string> extra;
  };
  auto o = std::make_shared<Options>();
  if (const char* env = std::getenv("LANDMARC_DOMAIN_ID"); env && *env) o->domain = std::atoi(env);
  auto* cmd = root.add_subcommand("swap-locator", kSwapLocatorDescription);
  cmd->add_option("--site", o->site, "Site file (the same as the running services')")->required();
  cmd->add_option("--old", o->old_id, "--id of the running locator to replace")->required();
  cmd->add_option("--new", o->new_id, "--id of the new locator")->required();
  cmd->add_option("--strength", o->strength,
                  "Ownership strength of the new one (default and minimum: the old one's + 1)")
      ->check(cli_checks::NonNegative);
  cmd->add_option("--shard", o->shard, "i/N of the old locator (default 0/1)");
  cmd->add_option("--domain", o->domain, "DDS domain (default: LANDMARC_DOMAIN_ID, else 0)")
      ->check(CLI::Range(0, 232));
  cmd->add_option("--qos-profiles", o->qos_profiles, "Fast DDS XML profiles file");
  cmd->add_option("--transport", o->transport,
                  "shm or udp, for this command and the new locator (udp, the locator's default, "
                  "survives restarts after a crash)")
      ->capture_default_str()
      ->check(CLI::IsMember({"shm", "udp"}));
  cmd->add_option("--log", o->log,
                  "Log file of the new locator (default: landmarc-locator-NEW.log here)");
  cmd->add_option("--timeout", o->timeout_s, "Give up (and stop the new one) after this long")
      ->capture_default_str()
      ->check(cli_checks::Positive);
  cmd->add_option("locator-args", o->extra,
                  "After --: more landmarc-locator options for the new instance (e.g. --k 4)");

  return [o]() -> int {
    if (o->old_id == o->new_id) throw UsageError("--old and --new must differ");
    load_site(o->site);  // fails early, naming the file, if it is wrong
    if (o->log.empty()) o->log = fmt::format("landmarc-locator-{}.log", o->new_id);
    const sigset_t signals = dds::block_stop_signals();

    dds::load_qos_profiles(o->qos_profiles);
    dds::Node node({o->domain, "landmarc-swap-locator", o->transport});
    auto locations = node.reader<LocationEstimatePubSubType>(dds::kLocations);
    auto health = node.reader<bus::HeartbeatPubSubType>(dds::kHealth);

    // The old locator must be running, and the new id must be free.
    std::map<std::string, Clock::time_point> beats;
    auto drain_health = [&] {
      health.drain([&](const bus::Heartbeat& h, const auto&) {
        if (h.role().to_string() == "locator") beats[h.service_id().to_string()] = Clock::now();
      });
    };
    const auto look_until = Clock::now() + std::chrono::seconds(3);
    while (Clock::now() < look_until && !beats.count(o->old_id)) {
      drain_health();
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (!beats.count(o->old_id)) {
      std::fprintf(stderr,
                   "landmarc swap-locator: no locator '%s' on DDS domain %d (no heartbeat in "
                   "3 s)\n",
                   o->old_id.c_str(), o->domain);
      return kExitFailure;
    }
    if (beats.count(o->new_id)) {
      std::fprintf(stderr, "landmarc swap-locator: a locator '%s' is already running\n",
                   o->new_id.c_str());
      return kExitUsage;
    }

    // What subscribers see now: the newest estimate of every tag (durable).
    std::map<std::string, TagTrace> tags;
    auto started = Clock::now();
    bool new_started = false;
    std::size_t duplicates = 0;
    std::map<std::pair<std::string, std::uint64_t>, std::string> seen;  // (tag, stamp) -> locator
    auto drain_locations = [&] {
      locations.drain([&](const LocationEstimate& e, const auto&) {
        const auto now = Clock::now();
        auto& t = tags[e.tag_id().to_string()];
        const std::string by = e.locator_id().to_string();
        if (new_started && t.last_arrival != Clock::time_point{})
          t.largest_gap_s = std::max(t.largest_gap_s,
                                     std::chrono::duration<double>(now - t.last_arrival).count());
        t.last_arrival = now;
        t.last_locator = by;
        if (by == o->new_id) t.from_new = true;
        auto [it, fresh] = seen.emplace(std::make_pair(e.tag_id().to_string(), e.stamp_ns()), by);
        // Counted from the start of the swap: on joining, a subscriber may
        // get one window from a standby and from the owner.
        if (!fresh && it->second != by && new_started) ++duplicates;
      });
    };
    const auto settle_until = Clock::now() + std::chrono::milliseconds(1500);
    while (Clock::now() < settle_until) {
      drain_locations();
      drain_health();
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    std::set<std::string> to_move;
    for (const auto& [id, t] : tags)
      if (t.last_locator == o->old_id) to_move.insert(id);
    if (to_move.empty())
      std::printf(
          "landmarc swap-locator: '%s' owns no tag at the moment; the new one takes over "
          "whatever it would publish\n",
          o->old_id.c_str());

    std::vector<std::string> args{"--id",        o->new_id,
                                  "--replace",   o->old_id,
                                  "--site",      fs::absolute(o->site).string(),
                                  "--domain",    std::to_string(o->domain),
                                  "--transport", o->transport};
    if (!o->qos_profiles.empty()) {
      args.push_back("--qos-profiles");
      args.push_back(fs::absolute(o->qos_profiles).string());
    }
    if (o->strength) {
      args.push_back("--strength");
      args.push_back(std::to_string(*o->strength));
    }
    if (!o->shard.empty()) {
      args.push_back("--shard");
      args.push_back(o->shard);
    }
    args.insert(args.end(), o->extra.begin(), o->extra.end());
    const std::string exe = find_service("landmarc-locator");
    // In its own session, so that it outlives this command (and a Ctrl-C
    // here does not reach it); detached below once the swap has succeeded.
    process::SpawnOptions spawn;
    spawn.argv = {exe};
    spawn.argv.insert(spawn.argv.end(), args.begin(), args.end());
    spawn.log = o->log;
    spawn.new_session = true;
    spawn.stdin_null = true;
    process::Child child;
    try {
      child = process::Child(spawn);
    } catch (const process::SpawnError& e) {
      std::fprintf(stderr, "landmarc swap-locator: %s\n", e.what());
      return kExitFailure;
    }
    std::printf("landmarc swap-locator: started '%s' (pid %d) to replace '%s' (%zu tags), log %s\n",
                o->new_id.c_str(), static_cast<int>(child.pid()), o->old_id.c_str(), to_move.size(),
                o->log.c_str());
    std::fflush(stdout);
    new_started = true;
    started = Clock::now();
    auto give_up = [&](const std::string& why) {
      std::fprintf(stderr, "landmarc swap-locator: %s; stopping '%s'. Its log ends:\n%s",
                   why.c_str(), o->new_id.c_str(), process::tail_lines(o->log, 8).c_str());
      child.stop();
      return kExitFailure;
    };
    bool all_moved = to_move.empty();
    Clock::time_point moved_at{};
    while (true) {
      timespec tick{0, 20'000'000};
      if (const int sig = sigtimedwait(&signals, nullptr, &tick); sig == SIGINT || sig == SIGTERM)
        return give_up("interrupted");
      drain_locations();
      drain_health();
      if (const auto ended = child.try_wait())
        return give_up(fmt::format("the new locator {}", ended->describe()));
      if (!all_moved) {
        all_moved = std::all_of(to_move.begin(), to_move.end(),
                                [&](const std::string& id) { return tags[id].from_new; });
        if (all_moved) moved_at = Clock::now();
      }
      // The old one exits by itself once the new one has taken over; its
      // heartbeat (once a second) stops.
      const bool old_gone =
          all_moved && Clock::now() - beats[o->old_id] > std::chrono::milliseconds(2500);
      if (old_gone) break;
      if (Clock::now() - started > std::chrono::duration<double>(o->timeout_s))
        return give_up(all_moved ? fmt::format("'{}' did not stop", o->old_id)
                                 : "the new locator does not publish every tag");
    }
    child.detach();  // the new locator runs on
    std::vector<double> gaps;
    for (const auto& id : to_move) gaps.push_back(tags[id].largest_gap_s * 1000);
    std::printf(
        "landmarc swap-locator: '%s' publishes all %zu tags of '%s' (after %.2f s), and '%s' "
        "has stopped.\n  largest gap per tag during the swap: p50 %.0f ms, max %.0f ms; "
        "estimates of one window from both: %zu\n",
        o->new_id.c_str(), to_move.size(), o->old_id.c_str(),
        std::chrono::duration<double>(moved_at - started).count(), o->old_id.c_str(),
        gaps.empty() ? 0.0 : percentile(gaps, 0.5),
        gaps.empty() ? 0.0 : *std::max_element(gaps.begin(), gaps.end()), duplicates);
    return duplicates ? kExitFailure : kExitOk;
  };
}

}  // namespace landmarc::cli
