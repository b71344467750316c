#pragma once
// Subcommands of the `landmarc` executable. Each add_*_command registers its
// options on `root` and returns the action that runs once it was chosen.

#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "landmarc/exit_codes.hpp"

// Declared only: CLI11 is header-only and costs seconds per translation unit
// that includes it; the .cpp files that register options include it.
namespace CLI {
class App;
}  // namespace CLI

namespace landmarc::cli {

using Action = std::function<int()>;

// A usage error found after parsing (bad combination or value): exit 2.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

using landmarc::kExitFailure;
using landmarc::kExitOk;
using landmarc::kExitUsage;

Action add_locate_command(CLI::App& root);
Action add_evaluate_command(CLI::App& root);
Action add_simulate_command(CLI::App& root);
Action add_paper_command(CLI::App& root);
Action add_up_command(CLI::App& root);
Action add_swap_locator_command(CLI::App& root);
// The same subcommand in `landmarc`, run by landmarc-live with argv[1..].
Action add_live_command(CLI::App& root, const char* name, const char* description, int argc,
                        char** argv);

inline constexpr const char* kUpDescription =
    "Run the whole system here: gateway, aggregator, locator, monitor and location hub as "
    "supervised processes, with a live table of estimates";
inline constexpr const char* kSwapLocatorDescription =
    "Replace a running locator by a new instance with no gap and no duplicate estimate: "
    "starts landmarc-locator --replace OLD, waits until it publishes every tag of the old "
    "one and the old one has stopped";

// A service executable beside this one, in the build tree's bin/, or the
// bare name for PATH.
std::string find_service(const std::string& name);

// "1,2,3" -> {1,2,3}; every k in 1..32.
std::vector<int> parse_k_list(const std::string& text);
// --window: positive and finite, or absent.
std::optional<double> checked_window(const std::optional<double>& w);
// --algorithm: one registered algorithm (or alias).
void check_algorithm(const std::string& name);
// --algorithm a,b: registered names, in the order given.
std::vector<std::string> parse_algorithm_list(const std::string& text);

}  // namespace landmarc::cli
