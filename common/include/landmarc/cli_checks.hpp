#pragma once
// Checks of numeric command-line options whose messages stay readable:
// CLI11's PositiveNumber and NonNegativeNumber name their bounds with
// std::to_string, which writes the largest double as 309 digits.

#include <CLI/CLI.hpp>
#include <cmath>
#include <string>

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

}  // namespace landmarc::cli_checks
