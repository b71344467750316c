// Estimates per second of each locator algorithm on the warehouse site
// (10,000 reference tags, 64 readers), in one run so the ratios are fair:
// one simulated window of the site's reference tags is the calibration, and
// a sample of its tracking tags in the same window are the queries. Prints
// one line per algorithm; calibration time (leave-one-out, lattice) apart.
//
//   bench_algorithms [--tags N] [--window S] [algorithm ...]
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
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
  std::vector<std::string> names;
  for (int i = 1; i < argc; ++i) {
    if (!std::strcmp(argv[i], "--tags") && i + 1 < argc)
      tags_wanted = std::strtoul(argv[++i], nullptr, 10);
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
  for (const auto& name : names) {
    auto locator = algorithms::make_locator(name, {site.k, &site});
    const auto t0 = std::chrono::steady_clock::now();
    auto cal = locator->calibrate(calibration.candidates());
    const auto t1 = std::chrono::steady_clock::now();
    std::vector<algorithms::Fix> out(static_cast<std::size_t>(n));
    int rounds = 0;
    auto t2 = std::chrono::steady_clock::now(), t3 = t2;
    do {  // at least 2 s of locating, windows 1 s apart for the filter
      for (auto& id : ids) id.time_s = rounds;
      locator->locate(*cal, queries, ids, out);
      ++rounds;
      t3 = std::chrono::steady_clock::now();
    } while (std::chrono::duration<double>(t3 - t2).count() < 2.0);
    const double secs = std::chrono::duration<double>(t3 - t2).count();
    std::printf("%-14s calibration %7.3f s   %10.0f estimates/s\n", name.c_str(),
                std::chrono::duration<double>(t1 - t0).count(),
                static_cast<double>(n) * rounds / secs);
  }
  return 0;
}
