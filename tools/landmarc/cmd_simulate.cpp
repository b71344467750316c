// landmarc simulate: readings and ground truth of a simulated site (CONTRACT 7).
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <atomic>
#include <chrono>
#include <csignal>
#include <cstdio>
#include <memory>

#include "commands.hpp"
#include "landmarc/output_file.hpp"
#include "landmarc/simulator.hpp"
#include "landmarc/tag_table.hpp"

namespace landmarc::cli {
namespace {

volatile std::sig_atomic_t g_stop = 0;
extern "C" void request_stop(int) { g_stop = 1; }

// Applies --profile over the site file's own choice.
void apply_profile(Site& site, const std::string& profile) {
  if (profile.empty()) return;
  if (profile == "daily")
    site.simulation.set_profile(config::DAILY);
  else if (profile == "day")
    site.simulation.set_profile(config::DAY);
  else if (profile == "night")
    site.simulation.set_profile(config::NIGHT);
  else
    throw UsageError(fmt::format("--profile: unknown profile '{}' (daily, day, night)", profile));
}

class CsvSink {
 public:
  explicit CsvSink(const std::string& path) : out_(path) {}
  void write(const fmt::memory_buffer& buf) {
    out_.write(std::string_view(buf.data(), buf.size()));
  }
  void close() { out_.finish(); }

 private:
  OutputFile out_;
};

}  // namespace

Action add_simulate_command(CLI::App& root) {
  struct Options {
    std::string site, readings, truth, profile;
    double duration = 0;
    std::uint64_t seed = 1;
    double chunk_s = 60;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = root.add_subcommand(
      "simulate", "Simulate the site's readers: write readings and ground truth (deterministic)");
  cmd->add_option("--site", o->site, "Site file (JSON) with an optional simulation section")
      ->required();
  cmd->add_option("--duration", o->duration, "Seconds of site time to simulate")->required();
  cmd->add_option("--seed", o->seed, "Seed: same site and seed give the same files")->required();
  cmd->add_option("--readings", o->readings, "Readings CSV to write")->required();
  cmd->add_option("--truth", o->truth, "Ground truth CSV to write")->required();
  cmd->add_option("--profile", o->profile,
                  "Activity: daily (day 08-18 h, else night), day or night; default: the site's")
      ->check(CLI::IsMember({"daily", "day", "night"}));
  cmd->add_option("--chunk", o->chunk_s, "Seconds of site time simulated between writes")
      ->capture_default_str();

  return [o] {
    if (!(std::isfinite(o->duration) && o->duration > 0 && o->duration <= kMaxSimulatedSeconds))
      throw UsageError(
          fmt::format("--duration: must be a positive number of seconds up to {}, got {}",
                      kMaxSimulatedSeconds, o->duration));
    if (!(std::isfinite(o->chunk_s) && o->chunk_s > 0))
      throw UsageError(
          fmt::format("--chunk: must be a positive number of seconds, got {}", o->chunk_s));
    // Installed first: setting up a large site takes a while, and a stop
    // request during it should still end the run cleanly.
    g_stop = 0;
    auto old_int = std::signal(SIGINT, request_stop);
    auto old_term = std::signal(SIGTERM, request_stop);
    struct Restore {
      decltype(old_int) i, t;
      ~Restore() {
        std::signal(SIGINT, i);
        std::signal(SIGTERM, t);
      }
    } restore{old_int, old_term};

    Site site = load_site(o->site);
    apply_profile(site, o->profile);
    std::unique_ptr<Simulator> sim;
    try {
      sim = std::make_unique<Simulator>(site, o->seed);
    } catch (const SiteError& e) {
      throw SiteError(fmt::format("{}: {}", o->site, e.what()));
    }
    const TagTable tags(site);
    spdlog::info(
        "simulating '{}': {} readers, {} reference + {} tracking tags, {} reader-tag paths, "
        "{} s, seed {}",
        site.name, site.readers.size(), site.reference_tags.size(), site.tracking_tags.size(),
        sim->link_count(), o->duration, o->seed);

    if (g_stop) {
      spdlog::error("interrupted while setting up; nothing written");
      return kExitFailure;
    }
    const auto started = std::chrono::steady_clock::now();
    CsvSink readings(o->readings);
    fmt::memory_buffer buf;
    fmt::format_to(std::back_inserter(buf), "time_s,reader_id,tag_id,value\n");
    std::vector<Reading> chunk;
    std::size_t total = 0;
    while (sim->now() < o->duration) {
      if (g_stop) {
        readings.write(buf);
        readings.close();
        spdlog::error("interrupted at site time {} s; {} readings written, files incomplete",
                      sim->now(), total);
        return kExitFailure;
      }
      chunk.clear();
      sim->advance(std::min(o->duration, sim->now() + o->chunk_s), chunk);
      for (const auto& r : chunk)
        fmt::format_to(std::back_inserter(buf), "{},{},{},{}\n", r.time_s,
                       site.readers[r.reader].id, tags.id(r.tag), r.value);
      readings.write(buf);
      buf.clear();
      total += chunk.size();
    }
    readings.write(buf);
    readings.close();
    write_truth_csv(o->truth, site, simulated_truth(*sim, site, o->duration));
    const double wall =
        std::chrono::duration<double>(std::chrono::steady_clock::now() - started).count();
    spdlog::info("{} readings to {}, truth to {} ({:.2f} s)", total, o->readings, o->truth, wall);
    return kExitOk;
  };
}

}  // namespace landmarc::cli
