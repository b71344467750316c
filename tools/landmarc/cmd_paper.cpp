// landmarc paper: the LANDMARC paper's experiments (figures 5-14) on the
// simulated testbeds of deploy/sites, beside what the paper reports.
#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <filesystem>
#include <map>

#include "commands.hpp"
#include "landmarc/cdf_plot.hpp"
#include "landmarc/simulator_experiments.hpp"

#ifndef LANDMARC_SITES_DIR
#define LANDMARC_SITES_DIR "deploy/sites"
#endif

namespace landmarc::cli {
namespace {

void print_figures(const std::vector<PaperFigure>& figures) {
  fmt::print("{:<6} {:<20} {:>6} {:>7} {:>7} {:>7} {:>7}  {}\n", "figure", "series", "count",
             "mean_m", "p50_m", "p90_m", "max_m", "paper");
  for (const auto& f : figures) {
    for (std::size_t i = 0; i < f.series.size(); ++i) {
      const auto& s = f.series[i];
      fmt::print("{:<6} {:<20} {:>6} {:>7.3f} {:>7.3f} {:>7.3f} {:>7.3f}  {}\n", i == 0 ? f.id : "",
                 s.label, s.stats.count, s.stats.mean_m, s.stats.p50_m, s.stats.p90_m,
                 s.stats.max_m, i == 0 ? f.paper_says : "");
    }
    fmt::print("{:<6} finding: {}: {}\n", "", f.finding,
               f.finding_holds ? "holds" : "DOES NOT HOLD");
  }
}

}  // namespace

Action add_paper_command(CLI::App& root) {
  struct Options {
    std::string sites = LANDMARC_SITES_DIR, out;
    std::uint64_t seed = kPaperDefaultSeed;
    int hours = 48;
    int seeds = 1;
    std::vector<std::string> only;
    bool check = false;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = root.add_subcommand(
      "paper", "Reproduce the LANDMARC paper's experiments on the simulated testbed");
  cmd->add_option("--sites", o->sites, "Directory of the paper-*.json site files")
      ->capture_default_str();
  cmd->add_option("--seed", o->seed, "Seed of the simulated environment")->capture_default_str();
  cmd->add_option("--hours", o->hours, "One-hour groups per run (the paper: 48)")
      ->capture_default_str()
      ->check(CLI::Range(1, 24 * 365));
  cmd->add_option("--seeds", o->seeds,
                  "Also repeat everything for this many seeds (seed, seed+1, ...) and print how "
                  "often each finding holds")
      ->capture_default_str()
      ->check(CLI::Range(1, 1000));
  cmd->add_option("--only", o->only, "Figures to run: fig5 fig6 fig7 fig8 fig12 fig14 fig9 rssi 3d")
      ->check(
          CLI::IsMember({"fig5", "fig6", "fig7", "fig8", "fig12", "fig14", "fig9", "rssi", "3d"}));
  cmd->add_option("--out", o->out, "Directory for the CDF plots (<figure>.svg); none if absent");
  cmd->add_flag("--check", o->check,
                "Exit 1 unless k = 4 on the standard placement has a median error in 0.8-1.2 m "
                "(and, with 48 or more groups, a worst error in 1.5-2.5 m)");

  return [o] {
    PaperOptions options{o->sites, o->seed, o->hours, o->only};
    if (o->check && !o->only.empty() &&
        std::find(o->only.begin(), o->only.end(), "fig5") == o->only.end())
      throw UsageError("--check needs fig5 among --only");
    spdlog::info("paper experiments: sites {}, seed {}, {} one-hour groups per run", o->sites,
                 o->seed, o->hours);
    const auto figures = run_paper_experiments(options);
    print_figures(figures);

    if (!o->out.empty()) {
      std::filesystem::create_directories(o->out);
      for (const auto& f : figures) {
        std::vector<CdfSeries> series;
        for (const auto& s : f.series) series.push_back({s.label, s.errors});
        const auto path = std::filesystem::path(o->out) / (f.id + ".svg");
        write_cdf_svg(path, fmt::format("{}: {}", f.id, f.title), series);
      }
      spdlog::info("CDF plots written to {}", o->out);
    }

    if (o->seeds > 1) {
      // How robust the findings are to the environment drawn by the seed.
      std::map<std::string, int> holds;
      std::map<std::string, std::vector<std::pair<std::string, double>>> mean_sum;
      int median_ok = 0, max_ok = 0;
      for (int i = 0; i < o->seeds; ++i) {
        PaperOptions other = options;
        other.seed = o->seed + static_cast<std::uint64_t>(i);
        for (const auto& f : run_paper_experiments(other)) {
          holds[f.id] += f.finding_holds ? 1 : 0;
          auto& sums = mean_sum[f.id];
          sums.resize(f.series.size());
          for (std::size_t j = 0; j < f.series.size(); ++j) {
            sums[j].first = f.series[j].label;
            sums[j].second += f.series[j].stats.mean_m / o->seeds;
          }
          if (f.id == "fig5") {
            const auto& s = f.series[3].stats;
            median_ok += s.p50_m >= 0.8 && s.p50_m <= 1.2;
            max_ok += s.max_m >= 1.5 && s.max_m <= 2.5;
          }
        }
      }
      fmt::print("\nover {} seeds ({}..{}):\n", o->seeds, o->seed, o->seed + o->seeds - 1);
      fmt::print("  fig5 k = 4 median in 0.8-1.2 m: {}/{}; worst in 1.5-2.5 m: {}/{}\n", median_ok,
                 o->seeds, max_ok, o->seeds);
      for (const auto& [id, n] : holds) {
        fmt::print("  {:<6} finding holds {:>3}/{}; mean error averaged over seeds:", id, n,
                   o->seeds);
        for (const auto& [label, m] : mean_sum[id]) fmt::print(" {} {:.3f};", label, m);
        fmt::print("\n");
      }
    }

    if (o->check) {
      const auto it = std::find_if(figures.begin(), figures.end(),
                                   [](const PaperFigure& f) { return f.id == "fig5"; });
      const auto& s = it->series[3].stats;
      bool ok = s.p50_m >= 0.8 && s.p50_m <= 1.2;
      if (o->hours >= 48) ok = ok && s.max_m >= 1.5 && s.max_m <= 2.5;
      if (!ok) {
        spdlog::error(
            "k = 4 on the standard placement: p50 {:.3f} m, max {:.3f} m: outside the "
            "paper's range",
            s.p50_m, s.max_m);
        return kExitFailure;
      }
      spdlog::info("k = 4 on the standard placement: p50 {:.3f} m, max {:.3f} m: as the paper",
                   s.p50_m, s.max_m);
    }
    return kExitOk;
  };
}

}  // namespace landmarc::cli
