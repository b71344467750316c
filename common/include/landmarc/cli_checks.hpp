#pragma once
// Command-line helpers shared by every program: parsing with the usual
// exit statuses, --log-level, and checks of numeric options whose messages
// stay readable:
// CLI11's PositiveNumber and NonNegativeNumber name their bounds with
// std::to_string, which writes the largest double as 309 digits.

#include <CLI/CLI.hpp>
#include <cmath>
#include <functional>
#include <iostream>
#include <optional>
#include <string>

#include "landmarc/exit_codes.hpp"

namespace landmarc::cli_checks {

namespace detail {
inline CLI::Validator number_check(bool allow_zero, const char* name) {
  return CLI::Validator(
      [allow_zero](std::string& input) -> std::string {
        double v = 0;
        if (!CLI::detail::lexical_cast(input, v)) return "'" + input + "' is not a number";
        if (!std::isfinite(v) || v < 0 || (!allow_zero && v == 0))
          return std::string("must be a ") +
                 (allow_zero ? "finite number >= 0" : "finite number > 0") + ", got " + input;
        return {};
      },
      name);
}
}  // namespace detail

// > 0 and finite.
inline const CLI::Validator Positive = detail::number_check(false, "POSITIVE");
// >= 0 and finite.
inline const CLI::Validator NonNegative = detail::number_check(true, "NONNEGATIVE");

// Adds --log-level (spdlog's level names) bound to `level`.
inline CLI::Option* add_log_level(CLI::App& app, std::string& level) {
  return app.add_option("--log-level", level, "trace, debug, info, warn, error or off")
      ->capture_default_str()
      ->check(CLI::IsMember({"trace", "debug", "info", "warn", "error", "critical", "off"}));
}

// Parses the command line into `app`. nullopt: go on. Else the exit status:
// 0 once --help is printed, 2 for a usage error, printed on stderr as
// "<app name>: <reason> (see --help)" unless `message` words it otherwise
// (it returns nullopt for the usual wording).
inline std::optional<int> parse(
    CLI::App& app, int argc, char** argv,
    const std::function<std::optional<std::string>(const CLI::ParseError&)>& message = {}) {
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::optional<std::string> worded;
    if (message) worded = message(e);
    std::cerr << (worded ? *worded : app.get_name() + ": " + e.what() + " (see --help)") << "\n";
    return kExitUsage;
  }
  return std::nullopt;
}

}  // namespace landmarc::cli_checks
