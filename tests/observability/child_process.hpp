#pragma once
// Child processes for the end-to-end tests: a program with its stdout
// readable line by line, ended with SIGTERM (then SIGKILL if it ignores it).
// Every wait has a bound so that a broken program fails the test instead of
// hanging it.

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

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
    int out[2];
    if (::pipe(out) != 0) throw std::runtime_error("pipe failed");
    std::vector<std::array<int, 2>> pipes(extra.size());
    for (auto& p : pipes)
      if (::pipe(p.data()) != 0) throw std::runtime_error("pipe failed");
    pid_ = ::fork();
    if (pid_ < 0) throw std::runtime_error("fork failed");
    if (pid_ == 0) {
      ::dup2(out[1], 1);
      if (!stderr_path.empty()) {
        const int err = ::open(stderr_path.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
        if (err >= 0) ::dup2(err, 2);
      }
      // Move the extra pipe ends to high numbers first so dup2 cannot clobber them.
      std::vector<int> ends;
      for (std::size_t i = 0; i < extra.size(); ++i)
        ends.push_back(::fcntl(extra[i].child_reads ? pipes[i][0] : pipes[i][1], F_DUPFD, 100));
      for (std::size_t i = 0; i < extra.size(); ++i) ::dup2(ends[i], extra[i].child_fd);
      std::vector<char*> args;
      for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
      args.push_back(nullptr);
      ::execv(args[0], args.data());
      ::_exit(127);
    }
    ::close(out[1]);
    out_ = out[0];
    for (std::size_t i = 0; i < extra.size(); ++i) {
      const bool child_reads = extra[i].child_reads;
      ::close(child_reads ? pipes[i][0] : pipes[i][1]);
      *extra[i].parent_fd = child_reads ? pipes[i][1] : pipes[i][0];
    }
  }
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;
  ~ChildProcess() {
    stop();
    if (out_ >= 0) ::close(out_);
  }

  pid_t pid() const { return pid_; }

  // The next line of stdout, or nullopt at end of file or after `timeout`.
  std::optional<std::string> read_line(std::chrono::milliseconds timeout) {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    for (;;) {
      if (auto nl = buffer_.find('\n'); nl != std::string::npos) {
        std::string line = buffer_.substr(0, nl);
        buffer_.erase(0, nl + 1);
        return line;
      }
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
          deadline - std::chrono::steady_clock::now());
      if (left.count() <= 0) return std::nullopt;
      pollfd p{out_, POLLIN, 0};
      if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
      char chunk[4096];
      const auto n = ::read(out_, chunk, sizeof chunk);
      if (n <= 0) return std::nullopt;
      buffer_.append(chunk, static_cast<std::size_t>(n));
    }
  }

  // SIGTERM, then SIGKILL after `grace`; returns the exit status (128 + signal
  // when killed by one), or -1 when it was already reaped.
  int stop(std::chrono::milliseconds grace = std::chrono::seconds(10)) {
    if (pid_ <= 0) return status_;
    ::kill(pid_, SIGTERM);
    return wait(grace);
  }

  // Waits for the child to end by itself, killing it after `timeout`.
  int wait(std::chrono::milliseconds timeout) {
    if (pid_ <= 0) return status_;
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    int status = 0;
    for (;;) {
      const pid_t r = ::waitpid(pid_, &status, WNOHANG);
      if (r == pid_) break;
      if (std::chrono::steady_clock::now() > deadline) {
        ::kill(pid_, SIGKILL);
        ::waitpid(pid_, &status, 0);
        break;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    pid_ = -1;
    status_ = WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
    return status_;
  }

 private:
  pid_t pid_ = -1;
  int out_ = -1;
  int status_ = -1;
  std::string buffer_;
};

}  // namespace landmarc::testing
