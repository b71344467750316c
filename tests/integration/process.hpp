#pragma once
// Child processes for the integration tests: started with fork/exec, output
// to a log file, stopped with SIGTERM (then SIGKILL) when the handle goes out
// of scope, so a failing assertion never leaves a service running. Children
// also get SIGKILL if the test process itself dies.

#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "../support/own_domain.hpp"
#include "landmarc/process.hpp"

namespace landmarc::test {

class Process {
 public:
  Process() = default;
  // Throws process::SpawnError when the program cannot be started.
  Process(const std::string& exe, const std::vector<std::string>& args,
          const std::filesystem::path& log, const std::vector<std::string>& env = {})
      : log_(log) {
    process::SpawnOptions o;
    o.argv = {exe};
    o.argv.insert(o.argv.end(), args.begin(), args.end());
    o.log = log.string();
    o.truncate_log = true;
    o.env = env;
    o.parent_death_signal = SIGKILL;
    child_ = process::Child(o);
  }

  pid_t pid() const { return child_.pid(); }
  // Sends `sig` to this child only; false once it has been reaped.
  bool signal(int sig) const { return child_.signal(sig); }

  // Exit status once it ended within `timeout`; nullopt if still running.
  std::optional<int> wait(std::chrono::duration<double> timeout) {
    if (auto s = child_.wait_for(timeout)) return s->shell_code();
    return std::nullopt;
  }

  // SIGTERM, then SIGKILL after 10 s. Returns the exit status.
  int stop() { return child_.status() || child_.running() ? child_.stop().shell_code() : -1; }

  std::string log() const { return process::read_text(log_.string()); }

 private:
  std::filesystem::path log_;
  process::Child child_;
};

// A fresh scratch folder per test.
inline std::filesystem::path scratch_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() /
             ("landmarc-test-" + name + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace landmarc::test
