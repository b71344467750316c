// landmarc: the command-line front end (README, Command line). The offline
// commands run here; `up` and `swap-locator` join a live system over DDS and
// run in landmarc-live, so that this executable does not load Fast DDS
// (about 10 ms of every start on a 2-core VM, most of it page faults).
#include "cli_main.hpp"

int main(int argc, char** argv) {
  using namespace landmarc::cli;
  return run_cli(
      argc, argv,
      {add_locate_command, add_evaluate_command, add_simulate_command, add_paper_command,
       [&](CLI::App& root) { return add_live_command(root, "up", kUpDescription, argc, argv); },
       [&](CLI::App& root) {
         return add_live_command(root, "swap-locator", kSwapLocatorDescription, argc, argv);
       }});
}
