#include "landmarc/process.hpp"

#include <fcntl.h>
#include <fmt/format.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>
#include <thread>
#include <utility>

extern char** environ;

namespace landmarc::process {

namespace {

// Where the child failed before exec, sent to the parent with errno.
enum class Stage : int { Session, Signals, DeathSignal, Stdin, Log, StderrLog, Pipes, Exec };

const char* stage_text(Stage s) {
  switch (s) {
    case Stage::Session:
      return "cannot start a new session";
    case Stage::Signals:
      return "cannot reset the signal mask";
    case Stage::DeathSignal:
      return "cannot set the parent-death signal";
    case Stage::Stdin:
      return "cannot open /dev/null";
    case Stage::Log:
      return "cannot open the log file";
    case Stage::StderrLog:
      return "cannot open the stderr file";
    case Stage::Pipes:
      return "cannot set up its pipes";
    case Stage::Exec:
      return "cannot execute it";
  }
  return "failed";
}

struct Failure {
  Stage stage;
  int error;
};

[[noreturn]] void child_fail(int report_fd, Stage stage) {
  const Failure f{stage, errno};
  // Nothing more can be done if the report cannot be written.
  [[maybe_unused]] const auto n = ::write(report_fd, &f, sizeof f);
  ::_exit(127);
}

bool is_executable_file(const std::string& path) {
  struct stat st {};
  return ::stat(path.c_str(), &st) == 0 && S_ISREG(st.st_mode) && ::access(path.c_str(), X_OK) == 0;
}

std::vector<std::string> environment_with(const std::vector<std::string>& extra) {
  std::vector<std::string> env;
  for (char** e = environ; e && *e; ++e) env.emplace_back(*e);
  for (const auto& add : extra) {
    const auto eq = add.find('=');
    const std::string name = add.substr(0, eq == std::string::npos ? add.size() : eq + 1);
    std::erase_if(env, [&](const std::string& e) { return e.rfind(name, 0) == 0; });
    env.push_back(add);
  }
  return env;
}

void close_quietly(int& fd) {
  if (fd >= 0) ::close(fd);
  fd = -1;
}

}  // namespace

std::string ExitStatus::describe() const {
  if (signal) return fmt::format("killed by signal {} ({})", signal, ::strsignal(signal));
  return fmt::format("exited with status {}", code);
}

ExitStatus ExitStatus::from_wait(int st) {
  ExitStatus s;
  if (WIFEXITED(st)) s.code = WEXITSTATUS(st);
  if (WIFSIGNALED(st)) s.signal = WTERMSIG(st);
  return s;
}

std::string find_program(const std::string& name) {
  if (name.empty()) return {};
  if (name.find('/') != std::string::npos) return is_executable_file(name) ? name : std::string{};
  const char* path = std::getenv("PATH");
  std::stringstream dirs(path && *path ? path : "/usr/local/bin:/usr/bin:/bin");
  for (std::string dir; std::getline(dirs, dir, ':');) {
    const std::string candidate = (dir.empty() ? std::string(".") : dir) + "/" + name;
    if (is_executable_file(candidate)) return candidate;
  }
  return {};
}

Child::Child(const SpawnOptions& o) {
  if (o.argv.empty()) throw SpawnError("spawn: no program given");
  const std::string exe = find_program(o.argv[0]);
  if (exe.empty())
    throw SpawnError(fmt::format("cannot start {}: no such executable (PATH searched)", o.argv[0]));
  // Everything the child needs, allocated here: after fork() it must not allocate.
  std::vector<char*> argv;
  for (const auto& a : o.argv) argv.push_back(const_cast<char*>(a.c_str()));
  argv.push_back(nullptr);
  const auto env_strings = environment_with(o.env);
  std::vector<char*> envp;
  for (const auto& e : env_strings) envp.push_back(const_cast<char*>(e.c_str()));
  envp.push_back(nullptr);
  const int log_flags = O_WRONLY | O_CREAT | O_CLOEXEC | (o.truncate_log ? O_TRUNC : O_APPEND);

  int report[2];
  if (::pipe2(report, O_CLOEXEC) != 0)
    throw SpawnError(fmt::format("cannot start {}: pipe: {}", exe, std::strerror(errno)));
  int out[2] = {-1, -1};
  std::vector<std::array<int, 2>> pipes(o.pipes.size(), {-1, -1});
  auto close_all = [&] {
    close_quietly(report[0]);
    close_quietly(report[1]);
    close_quietly(out[0]);
    close_quietly(out[1]);
    for (auto& p : pipes) {
      close_quietly(p[0]);
      close_quietly(p[1]);
    }
  };
  bool piped = !o.capture_stdout || ::pipe2(out, O_CLOEXEC) == 0;
  for (auto& p : pipes) piped = piped && ::pipe2(p.data(), O_CLOEXEC) == 0;
  if (!piped) {
    const int err = errno;
    close_all();
    throw SpawnError(fmt::format("cannot start {}: pipe: {}", exe, std::strerror(err)));
  }
  const pid_t parent = ::getpid();
  const pid_t pid = ::fork();
  if (pid < 0) {
    const int err = errno;
    close_all();
    throw SpawnError(fmt::format("cannot start {}: fork: {}", exe, std::strerror(err)));
  }
  if (pid == 0) {
    // The child: async-signal-safe calls only, then exec.
    const int fd_report = report[1];
    if (o.new_session && ::setsid() < 0) child_fail(fd_report, Stage::Session);
    if (o.new_process_group && !o.new_session && ::setpgid(0, 0) != 0)
      child_fail(fd_report, Stage::Session);
    sigset_t none;
    sigemptyset(&none);
    if (::sigprocmask(SIG_SETMASK, &none, nullptr) != 0) child_fail(fd_report, Stage::Signals);
    if (o.parent_death_signal) {
      if (::prctl(PR_SET_PDEATHSIG, *o.parent_death_signal) != 0)
        child_fail(fd_report, Stage::DeathSignal);
      if (::getppid() != parent) ::_exit(127);  // the parent is gone already
    }
    if (o.stdin_null) {
      const int in = ::open("/dev/null", O_RDONLY | O_CLOEXEC);
      if (in < 0 || ::dup2(in, STDIN_FILENO) < 0) child_fail(fd_report, Stage::Stdin);
    }
    // Pipe ends first to high numbers, so that no dup2 below clobbers them.
    for (std::size_t i = 0; i < o.pipes.size(); ++i) {
      const int end = o.pipes[i].child_reads ? pipes[i][0] : pipes[i][1];
      const int high = ::fcntl(end, F_DUPFD_CLOEXEC, 100);
      if (high < 0) child_fail(fd_report, Stage::Pipes);
      pipes[i][o.pipes[i].child_reads ? 0 : 1] = high;
    }
    if (o.capture_stdout && ::dup2(out[1], STDOUT_FILENO) < 0) child_fail(fd_report, Stage::Pipes);
    if (!o.log.empty()) {
      const int fd = ::open(o.log.c_str(), log_flags, 0644);
      if (fd < 0) child_fail(fd_report, Stage::Log);
      if ((!o.capture_stdout && ::dup2(fd, STDOUT_FILENO) < 0) || ::dup2(fd, STDERR_FILENO) < 0)
        child_fail(fd_report, Stage::Log);
    }
    if (!o.stderr_log.empty()) {
      const int fd = ::open(o.stderr_log.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
      if (fd < 0 || ::dup2(fd, STDERR_FILENO) < 0) child_fail(fd_report, Stage::StderrLog);
    }
    for (std::size_t i = 0; i < o.pipes.size(); ++i) {
      const int end = o.pipes[i].child_reads ? pipes[i][0] : pipes[i][1];
      if (::dup2(end, o.pipes[i].child_fd) < 0) child_fail(fd_report, Stage::Pipes);
    }
    ::execve(exe.c_str(), argv.data(), envp.data());
    child_fail(fd_report, Stage::Exec);
  }
  // The parent: the report pipe closes on exec; bytes on it mean failure.
  close_quietly(report[1]);
  Failure failure{};
  ssize_t n;
  do {
    n = ::read(report[0], &failure, sizeof failure);
  } while (n < 0 && errno == EINTR);
  close_quietly(report[0]);
  if (n == static_cast<ssize_t>(sizeof failure)) {
    int st = 0;
    ::waitpid(pid, &st, 0);
    close_all();
    throw SpawnError(fmt::format("cannot start {}: {}: {}", exe, stage_text(failure.stage),
                                 std::strerror(failure.error)));
  }
  pid_ = pid;
  if (o.capture_stdout) {
    close_quietly(out[1]);
    out_fd_ = out[0];
    out[0] = -1;
  }
  for (std::size_t i = 0; i < o.pipes.size(); ++i) {
    const bool child_reads = o.pipes[i].child_reads;
    close_quietly(child_reads ? pipes[i][0] : pipes[i][1]);
    pipe_fds_.push_back(child_reads ? pipes[i][1] : pipes[i][0]);
    (child_reads ? pipes[i][1] : pipes[i][0]) = -1;
  }
}

Child::Child(Child&& other) noexcept { *this = std::move(other); }

Child& Child::operator=(Child&& other) noexcept {
  if (this == &other) return *this;
  if (running()) stop();
  close_fds();
  pid_ = std::exchange(other.pid_, -1);
  out_fd_ = std::exchange(other.out_fd_, -1);
  pipe_fds_ = std::move(other.pipe_fds_);
  other.pipe_fds_.clear();
  buffer_ = std::move(other.buffer_);
  status_ = other.status_;
  return *this;
}

Child::~Child() {
  if (running()) stop();
  close_fds();
}

void Child::close_fds() { close_quietly(out_fd_); }

bool Child::signal(int sig) const { return pid_ > 0 && ::kill(pid_, sig) == 0; }

std::optional<ExitStatus> Child::try_wait() {
  if (pid_ <= 0) return status_;
  int st = 0;
  pid_t r;
  do {
    r = ::waitpid(pid_, &st, WNOHANG);
  } while (r < 0 && errno == EINTR);
  if (r == pid_ || (r < 0 && errno == ECHILD)) {
    // ECHILD: reaped elsewhere (e.g. SIGCHLD ignored); its status is unknown.
    status_ = r == pid_ ? ExitStatus::from_wait(st) : ExitStatus{};
    pid_ = -1;
  }
  return pid_ > 0 ? std::nullopt : status_;
}

std::optional<ExitStatus> Child::wait_for(std::chrono::duration<double> timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (auto s = try_wait()) return s;
    if (std::chrono::steady_clock::now() >= deadline) return std::nullopt;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

ExitStatus Child::wait() {
  if (pid_ > 0) {
    int st = 0;
    pid_t r;
    do {
      r = ::waitpid(pid_, &st, 0);
    } while (r < 0 && errno == EINTR);
    status_ = r == pid_ ? ExitStatus::from_wait(st) : ExitStatus{};
    pid_ = -1;
  }
  return status_.value_or(ExitStatus{});
}

ExitStatus Child::stop(std::chrono::duration<double> grace) {
  if (pid_ <= 0) return status_.value_or(ExitStatus{});
  signal(SIGTERM);
  if (auto s = wait_for(grace)) return *s;
  signal(SIGKILL);
  return wait();
}

pid_t Child::detach() { return std::exchange(pid_, -1); }

std::optional<std::string> Child::read_line(std::chrono::milliseconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  for (;;) {
    if (auto nl = buffer_.find('\n'); nl != std::string::npos) {
      std::string line = buffer_.substr(0, nl);
      buffer_.erase(0, nl + 1);
      return line;
    }
    if (out_fd_ < 0) return std::nullopt;
    const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(
        deadline - std::chrono::steady_clock::now());
    if (left.count() <= 0) return std::nullopt;
    pollfd p{out_fd_, POLLIN, 0};
    if (::poll(&p, 1, static_cast<int>(left.count())) <= 0) continue;
    char chunk[4096];
    const auto n = ::read(out_fd_, chunk, sizeof chunk);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) return std::nullopt;
    buffer_.append(chunk, static_cast<std::size_t>(n));
  }
}

std::string Child::read_all() {
  std::string all = std::move(buffer_);
  buffer_.clear();
  if (out_fd_ < 0) return all;
  char chunk[4096];
  for (;;) {
    const auto n = ::read(out_fd_, chunk, sizeof chunk);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    all.append(chunk, static_cast<std::size_t>(n));
  }
  return all;
}

ExitStatus run(const std::vector<std::string>& argv, const std::string& log) {
  SpawnOptions o;
  o.argv = argv;
  o.log = log;
  o.stdin_null = true;
  Child child(o);
  return child.wait();
}

std::string read_text(const std::string& path) {
  std::ifstream f(path);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

std::string tail_lines(const std::string& path, std::size_t lines) {
  std::ifstream f(path);
  std::vector<std::string> all;
  for (std::string l; std::getline(f, l);) all.push_back(l);
  std::string out;
  for (std::size_t i = all.size() > lines ? all.size() - lines : 0; i < all.size(); ++i)
    out += "  " + all[i] + "\n";
  return out;
}

}  // namespace landmarc::process
