#include <fmt/format.h>
#include <spdlog/spdlog.h>

#include "commands.hpp"
#include "landmarc/cdf_plot.hpp"
#include "landmarc/evaluation.hpp"
#include "landmarc/offline.hpp"
#include "landmarc/output_file.hpp"

namespace landmarc::cli {

Action add_evaluate_command(CLI::App& root) {
  struct Options {
    std::string site, readings, truth, k, cdf, algorithm = "landmarc";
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
  cmd->add_option("--algorithm", o->algorithm, "Locator algorithm")->capture_default_str();
  cmd->add_option("--threads", o->threads, "Locator threads (default 0: the machine's cores)")
      ->check(CLI::Range(0u, 1024u));
  cmd->add_flag("--json", o->json, "Print one JSON object per k instead of a table");
  cmd->add_option("--cdf", o->cdf, "Write the error CDF, one line per k, as SVG");

  return [o] {
    check_algorithm(o->algorithm);
    const auto window = checked_window(o->window);
    Site site = load_site(o->site);
    const std::vector<int> ks = o->k.empty() ? std::vector<int>{site.k} : parse_k_list(o->k);
    TagTable tags(site);
    auto file = read_readings(o->readings, site, tags);
    auto truth = read_truth(o->truth);

    std::vector<CdfSeries> series;
    if (!o->json)
      fmt::print("{:>3} {:>8} {:>9} {:>9} {:>9} {:>9}\n", "k", "count", "mean_m", "p50_m", "p90_m",
                 "max_m");
    for (int k : ks) {
      auto estimates = locate_readings(file.readings, site, tags, {window, k, o->threads});
      auto errors = estimate_errors(estimates, truth, window);
      if (errors.without_truth > 0)
        spdlog::warn("k={}: {} estimates have no ground truth and are not counted", k,
                     errors.without_truth);
      const auto s = summarize(errors.errors);
      if (o->json) {
        // The contract's object; "k" is added only when several k are compared.
        std::string k_field = ks.size() > 1 ? fmt::format("\"k\": {}, ", k) : "";
        fmt::print(
            "{{{}\"count\": {}, \"mean_m\": {}, \"p50_m\": {}, \"p90_m\": {}, \"max_m\": {}}}\n",
            k_field, s.count, format_number(s.mean_m), format_number(s.p50_m),
            format_number(s.p90_m), format_number(s.max_m));
      } else {
        fmt::print("{:>3} {:>8} {:>9.4f} {:>9.4f} {:>9.4f} {:>9.4f}\n", k, s.count, s.mean_m,
                   s.p50_m, s.p90_m, s.max_m);
      }
      series.push_back({fmt::format("k = {}", k), std::move(errors.errors)});
    }
    finish_stdout();  // the table is out (or its loss reported) before the CDF is written
    if (!o->cdf.empty()) {
      write_cdf_svg(o->cdf, fmt::format("LANDMARC error CDF: {}", site.name), series);
      spdlog::info("CDF written to {}", o->cdf);
    }
    return kExitOk;
  };
}

}  // namespace landmarc::cli
