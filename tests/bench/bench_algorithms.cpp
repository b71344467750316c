// Estimates per second of each locator algorithm on the warehouse site
// (10,000 reference tags, 64 readers), in one run so the ratios are fair:
// one simulated window of the site's reference tags is the calibration, and
// a sample of its tracking tags in the same window are the queries. Prints
// one line per algorithm; calibration time (leave-one-out, lattice) apart.
//
//   bench_algorithms [--tags N] [--window S] [--repeats R] [--share S] [algorithm ...]
//
// The first algorithm named is the one the others are compared with.
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <memory>
#include <string>
#include <vector>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/signals.hpp"
#include "landmarc/simulator.hpp"
#include "landmarc/tag_table.hpp"

int main(int argc, char** argv) {
  using namespace landmarc;
  std::size_t tags_wanted = 4096;
  double window = 15;
  int repeats = 5;
  double share_s = 1.0;
  std::vector<std::string> names;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--tags") && i + 1 < argc)
      tags_wanted = std::strtoul(argv[++i], nullptr, 10);
    else if (!std::strcmp(argv[i], "--repeats") && i + 1 < argc)
      repeats = std::max(1, std::atoi(argv[++i]));
    else if (!std::strcmp(argv[i], "--share") && i + 1 < argc)
      share_s = std::strtod(argv[++i], nullptr);
    else if (!std::strcmp(argv[i], "--window") && i + 1 < argc)
      window = std::strtod(argv[++i], nullptr);
    else
      names.emplace_back(argv[i]);
  }
  if (names.empty()) names = {"landmarc", "recommended"};
  Site site = load_site(std::string(LANDMARC_SITES_DIR) + "/warehouse.json");
  site.tracking_tags.resize(std::min(tags_wanted, site.tracking_tags.size()));
  site.index();
  TagTable tags(site);
  Simulator sim(site, 1);
  std::vector<Reading> readings;
  sim.advance(window, readings);
  auto windows = window_signals(readings, site.reader_count(), site.missing_value, std::nullopt);
  const auto& w = windows.front();
  CalibrationTable calibration(site);
  calibration.update(w);
  std::size_t first = 0;
  while (first < w.tags.size() && tags.is_reference(w.tags[first])) ++first;
  const auto n = static_cast<Eigen::Index>(w.tags.size() - first);
  const Eigen::MatrixXd queries = w.vectors.middleCols(static_cast<Eigen::Index>(first), n);
  std::vector<algorithms::TagTime> ids;
  for (std::size_t c = first; c < w.tags.size(); ++c) ids.push_back({tags.id(w.tags[c]), 0.0});
  std::printf("warehouse: %zu reference tags heard, %td tracking tags, %zu readers\n",
              calibration.heard_count(), n, site.reader_count());
  // Every algorithm calibrates once; then `repeats` rounds, each giving every
  // algorithm its share in turn (so a change of the machine's load hits all
  // of them alike), each share at least `share_s` seconds of locating,
  // windows 1 s apart for the filters. Rates per second of this thread's
  // CPU time (what the others on a shared machine do not take away) and of
  // wall time; the median over the rounds.
  struct Entry {
    std::string name;
    std::unique_ptr<algorithms::Locator> locator;
    std::shared_ptr<const algorithms::Calibration> cal;
    double calibration_s = 0;
    int windows = 0;
    std::vector<double> cpu_rate, wall_rate;
  };
  auto thread_cpu_s = [] {
    timespec t{};
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return static_cast<double>(t.tv_sec) + 1e-9 * static_cast<double>(t.tv_nsec);
  };
  std::vector<Entry> entries;
  for (const auto& name : names) {
    Entry e{name, algorithms::make_locator(name, {site.k, &site}), nullptr, 0, 0, {}, {}};
    const auto t0 = std::chrono::steady_clock::now();
    e.cal = e.locator->calibrate(calibration.candidates());
    e.calibration_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    entries.push_back(std::move(e));
  }
  std::vector<algorithms::Fix> out(static_cast<std::size_t>(n));
  for (int round = 0; round < repeats; ++round) {
    for (auto& e : entries) {
      int windows = 0;
      const double c0 = thread_cpu_s();
      const auto t0 = std::chrono::steady_clock::now();
      double wall = 0;
      do {
        for (auto& id : ids) id.time_s = e.windows;
        e.locator->locate(*e.cal, queries, ids, out);
        ++windows;
        ++e.windows;
        wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      } while (wall < share_s);
      const double cpu = thread_cpu_s() - c0;
      e.cpu_rate.push_back(static_cast<double>(n) * windows / cpu);
      e.wall_rate.push_back(static_cast<double>(n) * windows / wall);
    }
  }
  auto median = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : (v[v.size() / 2 - 1] + v[v.size() / 2]) / 2;
  };
  std::printf("%-20s %12s %14s %14s %14s %14s\n", "algorithm", "calibration", "est/s CPU",
              "min CPU", "max CPU", "est/s wall");
  for (const auto& e : entries)
    std::printf("%-20s %10.3f s %14.0f %14.0f %14.0f %14.0f\n", e.name.c_str(), e.calibration_s,
                median(e.cpu_rate), *std::min_element(e.cpu_rate.begin(), e.cpu_rate.end()),
                *std::max_element(e.cpu_rate.begin(), e.cpu_rate.end()), median(e.wall_rate));
  if (entries.size() > 1)
    for (std::size_t i = 1; i < entries.size(); ++i)
      std::printf("%s / %s, CPU time: %.2fx\n", entries[i].name.c_str(), entries[0].name.c_str(),
                  median(entries[i].cpu_rate) / median(entries[0].cpu_rate));
  return 0;
}
