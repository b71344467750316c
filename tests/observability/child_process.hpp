#pragma once
// Child processes for the end-to-end tests: a program with its stdout
// readable line by line, ended with SIGTERM (then SIGKILL if it ignores it).
// Every wait has a bound so that a broken program fails the test instead of
// hanging it.

#include <chrono>
#include <optional>
#include <string>
#include <vector>

#include "landmarc/process.hpp"

namespace landmarc::testing {

class ChildProcess {
 public:
  // Starts argv[0] (a path) with argv. stdout is captured; stderr goes to
  // `stderr_path` when given. Extra pipes: each {child_fd, parent_fd*, child_reads}.
  struct ExtraPipe {
    int child_fd;
    int* parent_fd;
    bool child_reads;
  };
  ChildProcess(const std::vector<std::string>& argv, const std::string& stderr_path = "",
               std::vector<ExtraPipe> extra = {}) {
    process::SpawnOptions o;
    o.argv = argv;
    o.capture_stdout = true;
    o.stderr_log = stderr_path;
    for (const auto& p : extra) o.pipes.push_back({p.child_fd, p.child_reads});
    child_ = process::Child(o);
    for (std::size_t i = 0; i < extra.size(); ++i) *extra[i].parent_fd = child_.parent_fd(i);
  }

  pid_t pid() const { return child_.pid(); }

  // The next line of stdout, or nullopt at end of file or after `timeout`.
  std::optional<std::string> read_line(std::chrono::milliseconds timeout) {
    return child_.read_line(timeout);
  }

  // SIGTERM, then SIGKILL after `grace`; returns the exit status (128 + signal
  // when killed by one), or -1 when it was already reaped.
  int stop(std::chrono::milliseconds grace = std::chrono::seconds(10)) {
    if (!child_.running()) return child_.status() ? child_.status()->shell_code() : -1;
    return child_.stop(grace).shell_code();
  }

  // Waits for the child to end by itself, killing it after `timeout`.
  int wait(std::chrono::milliseconds timeout) {
    if (!child_.running()) return child_.status() ? child_.status()->shell_code() : -1;
    if (auto s = child_.wait_for(timeout)) return s->shell_code();
    child_.signal(SIGKILL);
    return child_.wait().shell_code();
  }

 private:
  process::Child child_;
};

}  // namespace landmarc::testing
