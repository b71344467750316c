// `landmarc up` and `landmarc swap-locator` as seen from `landmarc`: every
// argument, options of the root included, goes to landmarc-live unparsed,
// which parses them with the real options (so `landmarc up --help` is the full
// help) and replaces this process, keeping its pid for whoever signals it.
#include <unistd.h>
#include <CLI/CLI.hpp>

#include <cerrno>
#include <cstring>
#include <iostream>

#include "commands.hpp"

namespace landmarc::cli {

Action add_live_command(CLI::App& root, const char* name, const char* description, int argc,
                        char** argv) {
  auto* cmd = root.add_subcommand(name, description);
  cmd->set_help_flag();  // landmarc-live prints the help
  cmd->prefix_command();
  cmd->allow_extras();
  return [argc, argv]() -> int {
    const std::string live = find_service("landmarc-live");
    std::vector<char*> args{const_cast<char*>(live.c_str())};
    args.insert(args.end(), argv + 1, argv + argc);
    args.push_back(nullptr);
    std::cout.flush();
    ::execvp(live.c_str(), args.data());
    std::cerr << "landmarc: cannot run " << live << ": " << std::strerror(errno)
              << " (it is built beside landmarc's services)\n";
    return kExitFailure;
  };
}

}  // namespace landmarc::cli
