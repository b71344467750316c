#pragma once
// The shared front end of `landmarc` and `landmarc-live`: the root options,
// parsing, dispatch to the chosen subcommand and the exit codes.

#include <functional>
#include <vector>

#include "commands.hpp"

namespace landmarc::cli {

using CommandAdder = std::function<Action(CLI::App&)>;

int run_cli(int argc, char** argv, const std::vector<CommandAdder>& adders);

}  // namespace landmarc::cli
