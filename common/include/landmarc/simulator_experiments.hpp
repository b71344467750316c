#pragma once
// The LANDMARC paper's experiments (section 5) on simulated testbeds: each
// figure's runs, evaluated exactly as `landmarc evaluate --window 3600` does
// (one group = one hour of readings = one estimate per tracking tag).

#include <filesystem>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "landmarc/evaluation.hpp"
#include "landmarc/simulator.hpp"

namespace landmarc {

inline constexpr double kGroupSeconds = 3600.0;
// The environment the reproduction reports by default (docs/simulator.md
// gives the figures over other seeds too).
inline constexpr std::uint64_t kPaperDefaultSeed = 3;

// Errors of one simulated run, per estimate, with the window each came from.
struct GroupedErrors {
  std::vector<double> errors;
  std::vector<double> window_start_s;
  // The errors of the windows whose hour of the day is in [from_h, to_h).
  std::vector<double> between_hours(double from_h, double to_h) const;
};

// Simulates `hours` one-hour groups of `site` and locates every tracking tag
// in every group with each k. Result i belongs to ks[i].
std::vector<GroupedErrors> simulate_and_evaluate(const Site& site, std::uint64_t seed, int hours,
                                                 const std::vector<int>& ks);

struct PaperSeries {
  std::string label;
  std::vector<double> errors;
  ErrorStats stats;
};

struct PaperFigure {
  std::string id;          // "fig5"
  std::string title;       // what is compared
  std::string paper_says;  // the paper's statement for this figure
  std::string finding;     // the qualitative finding checked
  bool finding_holds = false;
  std::vector<PaperSeries> series;
};

struct PaperOptions {
  std::filesystem::path sites_dir;  // holds the paper-*.json sites
  std::uint64_t seed = kPaperDefaultSeed;
  int hours = 48;                 // groups per run (the paper: 48)
  std::vector<std::string> only;  // figure ids to run; empty = all
};

// Site names the experiments read from sites_dir (without ".json").
std::vector<std::string> paper_site_names();

// Runs the experiments; throws SiteError when a site file is missing or bad.
std::vector<PaperFigure> run_paper_experiments(const PaperOptions& options);

}  // namespace landmarc
