#pragma once
// Child processes, once for every program that starts others (`landmarc up`,
// `landmarc swap-locator`, the tests): spawn with every step checked, wait,
// signal, stop, and capture of the child's output in a log file or a pipe.
//
// Safe in a process that already runs threads (DDS, logging): everything the
// child needs (argv, environment, resolved path) is prepared before fork(),
// and between fork() and exec the child makes only async-signal-safe calls.
// A failed exec is reported back to the parent through a close-on-exec pipe,
// so spawn() throws with the reason instead of leaving a child that exits 127.

#include <sys/types.h>

#include <chrono>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace landmarc::process {

class SpawnError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// How a child ended.
struct ExitStatus {
  int code = -1;   // exit code when it exited
  int signal = 0;  // the signal that killed it, else 0
  bool exited() const { return signal == 0; }
  // The shell's convention: the exit code, or 128 + the signal.
  int shell_code() const { return signal ? 128 + signal : code; }
  std::string describe() const;  // "exited with status 3", "killed by signal 9"
  static ExitStatus from_wait(int wait_status);
};

struct SpawnOptions {
  std::vector<std::string> argv;   // argv[0]: a path, or a name looked up in PATH
  std::string log;                 // stdout and stderr to this file; empty: inherited
  bool truncate_log = false;       // else appended
  std::string stderr_log;          // stderr to its own file instead (truncated)
  bool capture_stdout = false;     // stdout into a pipe, read with read_line()
  std::vector<std::string> env;    // NAME=VALUE added to (or replacing in) the environment
  bool new_session = false;        // setsid(): outlives us, a terminal's Ctrl-C does not reach it
  bool new_process_group = false;  // own process group (Ctrl-C reaches the parent only)
  std::optional<int> parent_death_signal;  // sent to the child when the parent dies
  bool stdin_null = false;                 // stdin from /dev/null
  // Extra pipes: `child_fd` in the child, the other end returned by parent_fd().
  struct Pipe {
    int child_fd;
    bool child_reads;
  };
  std::vector<Pipe> pipes;
};

// One child process, owned: the destructor stops it (SIGTERM, then SIGKILL
// after the grace period) unless it was detached or has ended.
class Child {
 public:
  Child() = default;
  explicit Child(const SpawnOptions& options);  // throws SpawnError
  Child(Child&& other) noexcept;
  Child& operator=(Child&& other) noexcept;
  Child(const Child&) = delete;
  Child& operator=(const Child&) = delete;
  ~Child();

  // The pid while the child has not been reaped, else -1 (never 0 or -1 to
  // kill(): signal() refuses those).
  pid_t pid() const { return pid_; }
  bool running() const { return pid_ > 0; }

  // Sends `sig`; false when there is no child (never signals a group).
  bool signal(int sig) const;
  // Reaps the child if it has ended.
  std::optional<ExitStatus> try_wait();
  // Waits up to `timeout`; nullopt if it still runs.
  std::optional<ExitStatus> wait_for(std::chrono::duration<double> timeout);
  ExitStatus wait();
  // SIGTERM, then SIGKILL after `grace`.
  ExitStatus stop(std::chrono::duration<double> grace = std::chrono::seconds(10));
  // The last status once reaped.
  std::optional<ExitStatus> status() const { return status_; }
  // Gives the child up: it keeps running and is no longer stopped or reaped here.
  pid_t detach();

  // The next line of captured stdout; nullopt at end of file or timeout.
  std::optional<std::string> read_line(std::chrono::milliseconds timeout);
  // Everything left on captured stdout, up to end of file.
  std::string read_all();
  // The parent's end of SpawnOptions::pipes[i] (owned by the caller).
  int parent_fd(std::size_t i) const { return i < pipe_fds_.size() ? pipe_fds_[i] : -1; }

 private:
  void close_fds();
  pid_t pid_ = -1;
  int out_fd_ = -1;
  std::vector<int> pipe_fds_;
  std::string buffer_;
  std::optional<ExitStatus> status_;
};

// Runs a program to its end, output to `log` (empty: inherited).
ExitStatus run(const std::vector<std::string>& argv, const std::string& log = {});

// The program PATH resolves `name` to (or `name` itself when it has a '/');
// empty when it is not found.
std::string find_program(const std::string& name);

// The whole of a text file, or its last `lines` lines ("" if unreadable).
std::string read_text(const std::string& path);
std::string tail_lines(const std::string& path, std::size_t lines);

}  // namespace landmarc::process
