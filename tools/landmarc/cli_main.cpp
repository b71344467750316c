#include "cli_main.hpp"

#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <CLI/CLI.hpp>

#include <iostream>

#include "landmarc/cli_checks.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/output_file.hpp"
#include "landmarc/site.hpp"

namespace landmarc::cli {

int run_cli(int argc, char** argv, const std::vector<CommandAdder>& adders) {
  // Logs go to stderr so that stdout stays machine-readable.
  spdlog::set_default_logger(spdlog::stderr_color_mt("landmarc"));
  spdlog::set_pattern("%^%l%$: %v");

  CLI::App app{"LANDMARC indoor location sensing with active RFID", "landmarc"};
  app.require_subcommand(1);
  std::string log_level = "info";
  cli_checks::add_log_level(app, log_level);

  std::vector<std::pair<CLI::App*, Action>> commands;
  for (const auto& adder : adders) {
    auto action = adder(app);
    commands.emplace_back(app.get_subcommands({}).back(), std::move(action));
  }
  // Root options after a subcommand are the root's, except for a subcommand
  // that hands its arguments on unparsed.
  for (auto& [sub, _] : commands)
    if (!sub->get_prefix_command()) sub->fallthrough();

  const auto done =
      cli_checks::parse(app, argc, argv, [&](const CLI::ParseError&) -> std::optional<std::string> {
        if (argc <= 1 || argv[1][0] == '-' || !app.get_subcommands().empty()) return std::nullopt;
        std::string known;
        for (auto& [sub, _] : commands) known += (known.empty() ? "" : ", ") + sub->get_name();
        return "landmarc: unknown subcommand '" + std::string(argv[1]) + "' (known: " + known + ")";
      });
  if (done) return *done;
  spdlog::set_level(spdlog::level::from_str(log_level));

  try {
    for (auto& [sub, action] : commands)
      if (sub->parsed()) {
        const int status = action();
        // Buffered output lost to a full disk or a closed pipe is a failure.
        std::cout.flush();
        landmarc::finish_stdout();
        return status;
      }
  } catch (const UsageError& e) {
    std::cerr << "landmarc: " << e.what() << " (see --help)\n";
    return kExitUsage;
  } catch (const landmarc::SiteError& e) {
    std::cerr << "landmarc: error: " << e.what() << "\n";
    return kExitUsage;
  } catch (const landmarc::CsvError& e) {
    std::cerr << "landmarc: error: " << e.what() << "\n";
    return kExitUsage;
  } catch (const std::exception& e) {
    std::cerr << "landmarc: error: " << e.what() << "\n";
    return kExitFailure;
  }
  return kExitUsage;
}

}  // namespace landmarc::cli
