// landmarc-live: the `landmarc` subcommands that join a live system over DDS
// (`up`, `swap-locator`). `landmarc up ...` runs this executable with its own
// arguments; it can be run directly too.
#include "cli_main.hpp"

int main(int argc, char** argv) {
  using namespace landmarc::cli;
  return run_cli(argc, argv, {add_up_command, add_swap_locator_command});
}
