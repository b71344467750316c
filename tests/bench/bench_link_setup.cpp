// Start-up of a big site: the simulator's reader-tag link setup, screened
// (the default) against the exact reference evaluation, in one run, and the
// readings of both over the first seconds compared value by value.
//   bench_link_setup [site.json] [seconds]   (default: the warehouse, 8 s)
// Exit status 1 when the two setups differ in any link or reading.
#include <fmt/format.h>

#include <algorithm>
#include <chrono>
#include <ctime>
#include <string>
#include <tuple>

#include "landmarc/simulator.hpp"

namespace {

using Clock = std::chrono::steady_clock;

struct Setup {
  double wall = 0, cpu = 0;
  std::size_t links = 0, exact_evaluations = 0;
  std::vector<landmarc::Reading> readings;
};

Setup measure(const landmarc::Site& site, landmarc::LinkSetup how, double seconds) {
  Setup s;
  const auto wall = Clock::now();
  const std::clock_t cpu = std::clock();
  landmarc::Simulator sim(site, 1, how);
  s.wall = std::chrono::duration<double>(Clock::now() - wall).count();
  s.cpu = double(std::clock() - cpu) / CLOCKS_PER_SEC;
  s.links = sim.link_count();
  s.exact_evaluations = sim.exact_link_evaluations();
  sim.advance(seconds, s.readings);
  return s;
}

bool same_readings(const std::vector<landmarc::Reading>& a,
                   const std::vector<landmarc::Reading>& b) {
  auto key = [](const landmarc::Reading& r) {
    return std::tie(r.time_s, r.reader, r.tag, r.value);
  };
  return std::ranges::equal(a, b, [&](const auto& x, const auto& y) { return key(x) == key(y); });
}

}  // namespace

int main(int argc, char** argv) {
  const std::string path = argc > 1 ? argv[1] : std::string(LANDMARC_SITES_DIR) + "/warehouse.json";
  const double seconds = argc > 2 ? std::stod(argv[2]) : 8.0;
  try {
    const auto site = landmarc::load_site(path);
    fmt::print("{}: {} readers, {} tags, {} reader-tag pairs\n", path, site.readers.size(),
               site.reference_tags.size() + site.tracking_tags.size(),
               site.readers.size() * (site.reference_tags.size() + site.tracking_tags.size()));
    const Setup exact = measure(site, landmarc::LinkSetup::Exact, seconds);
    const Setup screened = measure(site, landmarc::LinkSetup::Screened, seconds);
    for (const auto& [name, s] : {std::pair{"exact (reference)", &exact}, {"screened", &screened}})
      fmt::print("  {:18} setup {:7.2f} s wall {:7.2f} s cpu  {} links, {} evaluated exactly\n",
                 name, s->wall, s->cpu, s->links, s->exact_evaluations);
    const bool same =
        exact.links == screened.links && same_readings(exact.readings, screened.readings);
    fmt::print(
        "  screened setup {:.1f}x faster (cpu), {:.1f}x (wall); first {} s: {} readings, {}\n",
        exact.cpu / screened.cpu, exact.wall / screened.wall, seconds, screened.readings.size(),
        same ? "identical" : "DIFFERENT");
    return same ? 0 : 1;
  } catch (const std::exception& e) {
    fmt::print(stderr, "bench_link_setup: {}\n", e.what());
    return 2;
  }
}
