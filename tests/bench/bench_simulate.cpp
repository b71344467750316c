// Simulator throughput: the warehouse (64 readers, 110,000 tags, RSSI) for
// 60 s of site time on one core, and the paper testbed for 48 hours.
// Prints its figures; exit status 1 when the warehouse misses real time.
#include <fmt/format.h>

#include <chrono>
#include <ctime>
#include <iterator>

#include "landmarc/simulator.hpp"
#include "landmarc/tag_table.hpp"

namespace {

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}
double cpu_seconds() { return double(std::clock()) / CLOCKS_PER_SEC; }

struct Figures {
  double setup_wall = 0, setup_cpu = 0, run_wall = 0, run_cpu = 0, format_wall = 0, format_cpu = 0;
  std::size_t readings = 0, bytes = 0, links = 0;
};

// Simulates `duration` seconds in one-second steps (as the reader gateway
// does) and formats every reading as a CSV row in memory.
Figures measure(const landmarc::Site& site, double duration) {
  Figures f;
  auto wall = Clock::now();
  double cpu = cpu_seconds();
  landmarc::Simulator sim(site, 1);
  f.setup_wall = seconds_since(wall);
  f.setup_cpu = cpu_seconds() - cpu;
  f.links = sim.link_count();
  const landmarc::TagTable tags(site);
  std::vector<landmarc::Reading> chunk;
  fmt::memory_buffer row;
  for (double t = 0; t < duration;) {
    t = std::min(duration, t + 1.0);
    chunk.clear();
    wall = Clock::now();
    cpu = cpu_seconds();
    sim.advance(t, chunk);
    f.run_wall += seconds_since(wall);
    f.run_cpu += cpu_seconds() - cpu;
    wall = Clock::now();
    cpu = cpu_seconds();
    for (const auto& r : chunk) {
      row.clear();
      fmt::format_to(std::back_inserter(row), "{},{},{},{}\n", r.time_s, site.readers[r.reader].id,
                     tags.id(r.tag), r.value);
      f.bytes += row.size();
    }
    f.format_wall += seconds_since(wall);
    f.format_cpu += cpu_seconds() - cpu;
    f.readings += chunk.size();
  }
  return f;
}

void print(const char* name, double duration, const Figures& f) {
  const double total_wall = f.setup_wall + f.run_wall + f.format_wall;
  fmt::print(
      "{}: {:.0f} s of site time, {} reader-tag paths\n"
      "  setup      {:8.2f} s wall {:8.2f} s cpu\n"
      "  simulate   {:8.2f} s wall {:8.2f} s cpu  {} readings ({:.0f} per cpu second)\n"
      "  CSV rows   {:8.2f} s wall {:8.2f} s cpu  {:.1f} MB\n"
      "  total      {:8.2f} s wall: {:.2f} x real time\n",
      name, duration, f.links, f.setup_wall, f.setup_cpu, f.run_wall, f.run_cpu, f.readings,
      f.run_cpu > 0 ? double(f.readings) / f.run_cpu : 0.0, f.format_wall, f.format_cpu,
      double(f.bytes) / 1e6, total_wall, duration / total_wall);
}

}  // namespace

int main(int argc, char** argv) {
  const std::string sites = argc > 1 ? argv[1] : LANDMARC_SITES_DIR;
  try {
    const auto paper = landmarc::load_site(sites + "/paper-standard.json");
    print("paper-standard (POWER_LEVEL)", 48 * 3600.0, measure(paper, 48 * 3600.0));
    auto load = Clock::now();
    const auto warehouse = landmarc::load_site(sites + "/warehouse.json");
    fmt::print("warehouse site file loaded and expanded in {:.2f} s\n", seconds_since(load));
    const auto f = measure(warehouse, 60.0);
    print("warehouse (RSSI_DBM)", 60.0, f);
    // CPU time is what one dedicated core would take; wall time also counts
    // waiting for a core on a shared machine.
    const double wall = f.setup_wall + f.run_wall + f.format_wall;
    const double cpu = f.setup_cpu + f.run_cpu + f.format_cpu;
    fmt::print(
        "warehouse, 60 s of site time: {:.1f} s wall, {:.1f} s cpu (limit 60 s on one core): {}\n",
        wall, cpu, cpu < 60.0 ? "ok" : "TOO SLOW");
    return cpu < 60.0 ? 0 : 1;
  } catch (const std::exception& e) {
    fmt::print(stderr, "bench_simulate: {}\n", e.what());
    return 2;
  }
}
