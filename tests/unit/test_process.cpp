// The process library: spawn with every step checked, wait, signal, stop,
// output captured to a log or a pipe. Real child processes (/bin/sh).

#include <gtest/gtest.h>
#include <signal.h>

#include <atomic>
#include <filesystem>
#include <thread>
#include <vector>

#include "landmarc/process.hpp"
#include "temp_dir.hpp"

namespace landmarc::process {
namespace {

TEST(Process, AMissingProgramIsAnErrorNamingIt) {
  SpawnOptions o;
  o.argv = {"/nonexistent/landmarc-no-such-program"};
  try {
    Child c(o);
    FAIL() << "spawned a program that does not exist";
  } catch (const SpawnError& e) {
    EXPECT_NE(std::string(e.what()).find("landmarc-no-such-program"), std::string::npos)
        << e.what();
  }
  o.argv = {"landmarc-no-such-program-in-path"};
  EXPECT_THROW(Child{o}, SpawnError);
}

TEST(Process, AnUnwritableLogIsAnErrorNotASilentChild) {
  SpawnOptions o;
  o.argv = {"/bin/sh", "-c", "exit 0"};
  o.log = "/nonexistent-dir/child.log";
  try {
    Child c(o);
    FAIL() << "started with a log it cannot write";
  } catch (const SpawnError& e) {
    EXPECT_NE(std::string(e.what()).find("log file"), std::string::npos) << e.what();
  }
}

TEST(Process, CapturesOutputInTheLogAndTheExitCode) {
  testing::TempDir dir;
  const auto log = (dir.path() / "child.log").string();
  SpawnOptions o;
  o.argv = {"sh", "-c", "echo to-stdout; echo to-stderr >&2; echo $LANDMARC_X; exit 3"};
  o.log = log;
  o.env = {"LANDMARC_X=from-env"};
  Child c(o);
  const auto status = c.wait();
  EXPECT_TRUE(status.exited());
  EXPECT_EQ(status.code, 3);
  EXPECT_EQ(status.describe(), "exited with status 3");
  const auto text = read_text(log);
  EXPECT_NE(text.find("to-stdout"), std::string::npos) << text;
  EXPECT_NE(text.find("to-stderr"), std::string::npos) << text;
  EXPECT_NE(text.find("from-env"), std::string::npos) << text;
  EXPECT_EQ(tail_lines(log, 1), "  from-env\n");
}

// After the child is reaped there is no pid to signal: never kill(-1, ...)
// (every process the user may signal) nor kill(0, ...) (our own group).
TEST(Process, AReapedChildIsNeverSignalled) {
  SpawnOptions o;
  o.argv = {"/bin/sh", "-c", "exit 0"};
  Child c(o);
  EXPECT_GT(c.pid(), 0);
  c.wait();
  EXPECT_FALSE(c.running());
  EXPECT_FALSE(c.signal(SIGTERM));
  EXPECT_FALSE(c.signal(0));
  Child none;
  EXPECT_FALSE(none.signal(SIGTERM));
  EXPECT_EQ(none.stop().code, -1);
}

TEST(Process, StopEndsAChildWithSigtermOrSigkill) {
  SpawnOptions o;
  // exec: a shell that forked `sleep` would leave it holding the test's
  // output open for 30 s after the shell was stopped.
  o.argv = {"/bin/sh", "-c", "exec sleep 30"};
  Child c(o);
  EXPECT_FALSE(c.try_wait());
  const auto s = c.stop(std::chrono::seconds(10));
  EXPECT_EQ(s.signal, SIGTERM);
  EXPECT_EQ(s.shell_code(), 128 + SIGTERM);
  // One that ignores SIGTERM gets SIGKILL after the grace period.
  o.argv = {"/bin/sh", "-c", "trap '' TERM; echo ready; exec sleep 30"};
  o.capture_stdout = true;
  Child stubborn(o);
  ASSERT_EQ(stubborn.read_line(std::chrono::seconds(10)), std::optional<std::string>("ready"));
  EXPECT_EQ(stubborn.stop(std::chrono::milliseconds(200)).signal, SIGKILL);
}

// Spawning from a process whose other threads allocate all the time (as DDS
// threads do): the child allocates nothing between fork and exec.
TEST(Process, SpawnsWhileOtherThreadsAllocate) {
  std::atomic<bool> done{false};
  std::vector<std::thread> busy;
  for (int t = 0; t < 2; ++t)
    busy.emplace_back([&] {
      while (!done) {
        std::vector<std::string> v(64, std::string(100, 'x'));
        v.clear();
      }
    });
  int ok = 0;
  for (int i = 0; i < 40; ++i) {
    SpawnOptions o;
    o.argv = {"/bin/sh", "-c", "exit 7"};
    Child c(o);
    if (c.wait().code == 7) ++ok;
  }
  done = true;
  for (auto& t : busy) t.join();
  EXPECT_EQ(ok, 40);
}

TEST(Process, RunWaitsForTheEnd) {
  EXPECT_EQ(run({"/bin/sh", "-c", "exit 5"}).code, 5);
  EXPECT_EQ(find_program("sh").empty(), false);
  EXPECT_EQ(find_program("landmarc-no-such-program"), "");
}

}  // namespace
}  // namespace landmarc::process
