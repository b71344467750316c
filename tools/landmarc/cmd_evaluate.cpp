#include <fmt/format.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <iostream>

#include "commands.hpp"
#include "landmarc/algorithms/offline_locate.hpp"
#include "landmarc/cdf_plot.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/huge_pages.hpp"
#include "landmarc/output_file.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc::cli {

Action add_evaluate_command(CLI::App& root) {
  struct Options {
    std::string site, readings, truth, k, cdf, algorithm;
    std::optional<double> window;
    unsigned threads = 0;
    bool json = false;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = root.add_subcommand("evaluate", "Locate, then compare with ground truth");
  cmd->add_option("--site", o->site, "Site file (JSON)")->required();
  cmd->add_option("--readings", o->readings, "Readings CSV")->required();
  cmd->add_option("--truth", o->truth, "Ground truth CSV: time_s,tag_id,x,y,z")->required();
  cmd->add_option("--window", o->window, "Window length in seconds (default: one window)");
  cmd->add_option("--k", o->k, "k, or a comma-separated list of k (e.g. 1,2,3,4,5)");
  cmd->add_option("--algorithm", o->algorithm,
                  "Locator algorithm, or a comma-separated list to compare (default: the site's "
                  "locator.algorithm, else landmarc): " +
                      algorithms::algorithm_names());
  cmd->add_option("--threads", o->threads,
                  "Threads reading the readings file and locating (default 0: the machine's cores)")
      ->check(CLI::Range(0u, 1024u));
  cmd->add_flag("--json", o->json, "Print one JSON object per k and algorithm instead of a table");
  cmd->add_option("--cdf", o->cdf, "Write the error CDF, one line per k and algorithm, as SVG");

  return [o] {
    const auto window = checked_window(o->window);
    // A big site is millions of small objects: on 2 MiB pages they take a
    // five-hundredth of the page faults (docs: README, "Performance").
    advise_huge_pages_for_heap(std::size_t{128} << 20);
    Site site = load_site(o->site);
    const auto names = parse_algorithm_list(o->algorithm.empty() ? site.algorithm : o->algorithm);
    const std::vector<int> ks = o->k.empty() ? std::vector<int>{site.k} : parse_k_list(o->k);
    TagTable tags(site);
    WorkerPool pool(o->threads);
    auto file = read_readings(o->readings, site, tags, &pool);
    auto truth = read_truth(o->truth);
    std::size_t out_of_range = 0;
    const auto windows = window_signals(file.readings, site.reader_count(), site.missing_value,
                                        window, &out_of_range);
    if (out_of_range)
      spdlog::warn("{} readings skipped: time_s / window beyond +-2^53 windows (out of range)",
                   out_of_range);

    const bool several = names.size() > 1;
    struct Row {
      std::string name;
      int k;
      ErrorStats stats;
      std::optional<double> within;
    };
    std::vector<Row> rows;
    std::vector<CdfSeries> series;
    for (const auto& name : names) {
      for (int k : ks) {
        auto locator = algorithms::make_locator(name, {k, &site, &pool});
        auto located = algorithms::locate_windows(windows, site, tags, *locator);
        auto errors = estimate_errors(located.estimates, truth, window);
        if (errors.without_truth > 0)
          spdlog::warn("{} k={}: {} estimates have no ground truth and are not counted", name, k,
                       errors.without_truth);
        rows.push_back({name, k, summarize(errors.errors),
                        algorithms::fraction_within_estimate(located, truth, window)});
        std::string label = several ? name : "";
        if (ks.size() > 1 || !several)
          label += fmt::format("{}k = {}", label.empty() ? "" : ", ", k);
        series.push_back({std::move(label), std::move(errors.errors)});
      }
    }
    // The error-estimate column only when an algorithm publishes estimates.
    const bool any_within =
        std::any_of(rows.begin(), rows.end(), [](const Row& r) { return r.within.has_value(); });
    const int name_width = several ? 22 : 0;
    if (!o->json)
      fmt::print("{:<{}}{:>3} {:>8} {:>9} {:>9} {:>9} {:>9}{}\n", several ? "algorithm" : "",
                 name_width, "k", "count", "mean_m", "p50_m", "p90_m", "max_m",
                 any_within ? "  within_est" : "");
    for (const auto& r : rows) {
      const auto& st = r.stats;
      if (o->json) {
        // The contract's object; "algorithm" and "k" are added only when
        // several are compared, "within_estimate" when the algorithm has one.
        std::string extra = several ? fmt::format("\"algorithm\": \"{}\", ", r.name) : "";
        if (ks.size() > 1) extra += fmt::format("\"k\": {}, ", r.k);
        std::string tail =
            r.within ? fmt::format(", \"within_estimate\": {}", format_number(*r.within)) : "";
        fmt::print(
            "{{{}\"count\": {}, \"mean_m\": {}, \"p50_m\": {}, \"p90_m\": {}, \"max_m\": "
            "{}{}}}\n",
            extra, st.count, format_number(st.mean_m), format_number(st.p50_m),
            format_number(st.p90_m), format_number(st.max_m), tail);
      } else {
        fmt::print("{:<{}}{:>3} {:>8} {:>9.4f} {:>9.4f} {:>9.4f} {:>9.4f}{}\n",
                   several ? r.name : "", name_width, r.k, st.count, st.mean_m, st.p50_m, st.p90_m,
                   st.max_m,
                   !any_within ? ""
                   : r.within  ? fmt::format("  {:>10.3f}", *r.within)
                               : "  "
                                 "         -");
      }
    }
    finish_stdout();  // the table is out (or its loss reported) before the CDF is written
    if (!o->cdf.empty()) {
      write_cdf_svg(o->cdf, fmt::format("Location error CDF: {}", site.name), series);
      spdlog::info("CDF written to {}", o->cdf);
    }
    return kExitOk;
  };
}

}  // namespace landmarc::cli
