#pragma once
// Child processes for the integration tests: started with fork/exec, output
// to a log file, stopped with SIGTERM (then SIGKILL) when the handle goes out
// of scope, so a failing assertion never leaves a service running. Children
// also get SIGKILL if the test process itself dies.

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <optional>
#include <string>
#include <vector>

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

// A DDS domain of this test process alone (ctest runs every test in its own
// process), away from the default domain 0. Tests run side by side, and an id
// from the pid alone can be another test's (pids 200 apart), so a domain is
// claimed by an exclusive lock on a file that the kernel releases when the
// process exits; the hub's Python tests claim theirs the same way
// (tests/hub/own_domain.py).
inline int own_domain() {
  static const int domain = [] {
    const auto folder = std::filesystem::temp_directory_path() / "landmarc-test-domains";
    std::error_code ec;
    std::filesystem::create_directories(folder, ec);
    const int start = static_cast<int>(::getpid() % 200);
    for (int i = 0; i < 200; ++i) {
      const int d = 20 + (start + i) % 200;
      const auto path = folder / (std::to_string(d) + ".lock");
      const int fd = ::open(path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0666);
      if (fd < 0) continue;
      if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return d;  // fd kept open: the lock lasts
      ::close(fd);
    }
    return 20 + start;  // every domain taken: the pid's own
  }();
  return domain;
}

// A fresh scratch folder per test.
inline std::filesystem::path scratch_dir(const std::string& name) {
  auto dir = std::filesystem::temp_directory_path() /
             ("landmarc-test-" + name + "-" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

}  // namespace landmarc::test
