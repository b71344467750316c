#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <string>
#include <vector>

#include "commands.hpp"
#include "landmarc/algorithms/offline_locate.hpp"
#include "landmarc/huge_pages.hpp"
#include "landmarc/output_file.hpp"
#include "landmarc/worker_pool.hpp"

namespace landmarc::cli {

Action add_locate_command(CLI::App& root) {
  struct Options {
    std::string site, readings, out, k, algorithm;
    std::optional<double> window;
    unsigned threads = 0;
  };
  auto o = std::make_shared<Options>();
  auto* cmd = root.add_subcommand("locate", "Estimate tracking-tag positions from a readings file");
  cmd->add_option("--site", o->site, "Site file (JSON)")->required();
  cmd->add_option("--readings", o->readings, "Readings CSV: time_s,reader_id,tag_id,value")
      ->required();
  cmd->add_option("--out", o->out, "Estimates CSV to write (- for standard output)")->required();
  cmd->add_option("--window", o->window, "Window length in seconds (default: one window)");
  cmd->add_option("--k", o->k, "Number of nearest reference tags (default: the site's k)");
  cmd->add_option("--algorithm", o->algorithm,
                  "Locator algorithm (default: the site's locator.algorithm, else landmarc): " +
                      algorithms::algorithm_names());
  cmd->add_option("--threads", o->threads,
                  "Threads reading the readings file and locating (default 0: the machine's cores)")
      ->check(CLI::Range(0u, 1024u));

  return [o] {
    // Each stage's wall time, at debug level: where a long run goes.
    auto mark = std::chrono::steady_clock::now();
    auto stage = [&mark](std::string_view what) {
      const auto now = std::chrono::steady_clock::now();
      spdlog::debug("locate: {} in {:.3f} s", what,
                    std::chrono::duration<double>(now - mark).count());
      mark = now;
    };
    const auto window = checked_window(o->window);
    // A big site is millions of small objects: on 2 MiB pages they take a
    // five-hundredth of the page faults (docs: README, "Performance").
    advise_huge_pages_for_heap(std::size_t{128} << 20);
    Site site = load_site(o->site);
    stage("site loaded");
    if (o->algorithm.empty()) o->algorithm = site.algorithm;
    check_algorithm(o->algorithm);
    int k = site.k;
    if (!o->k.empty()) {
      auto ks = parse_k_list(o->k);
      if (ks.size() != 1) throw UsageError("locate: --k takes a single value");
      k = ks.front();
    }
    TagTable tags(site);
    WorkerPool pool(o->threads);
    auto file = read_readings(o->readings, site, tags, &pool);
    stage("readings parsed");
    auto locator = algorithms::make_locator(o->algorithm, {k, &site, &pool});
    std::size_t out_of_range = 0;
    auto windows = window_signals(file.readings, site.reader_count(), site.missing_value, window,
                                  &out_of_range);
    if (out_of_range)
      spdlog::warn("{} readings skipped: time_s / window beyond +-2^53 windows (out of range)",
                   out_of_range);
    stage("signal vectors built");
    auto estimates = algorithms::locate_windows(windows, site, tags, *locator).estimates;
    stage("tags located");
    // Rows formatted in blocks on the pool's threads, written in order.
    OutputFile out(o->out);
    out.write(estimates_header() + '\n');
    constexpr std::size_t kRowsPerBlock = 2048;
    const std::size_t blocks = (estimates.size() + kRowsPerBlock - 1) / kRowsPerBlock;
    std::vector<std::string> text(blocks);
    pool.parallel_for(blocks, [&](std::size_t b) {
      const std::size_t end = std::min(estimates.size(), (b + 1) * kRowsPerBlock);
      text[b].reserve((end - b * kRowsPerBlock) * 96);
      for (std::size_t i = b * kRowsPerBlock; i < end; ++i) {
        append_estimate_row(text[b], estimates[i]);
        text[b] += '\n';
      }
    });
    for (auto& t : text) {
      out.write(t);
      t = {};
    }
    out.finish();
    stage("estimates written");
    spdlog::info("{}: {} readings used, {} skipped; {} estimates written to {}", o->readings,
                 file.readings.size(), file.rejected.total(), estimates.size(), o->out);
    return kExitOk;
  };
}

}  // namespace landmarc::cli
