// Stop callbacks are removed with their registration, so none runs after
// what it captures is gone.

#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>
#include <CLI/CLI.hpp>

#include <chrono>
#include <csignal>
#include <thread>

#include "landmarc/dds/service.hpp"

namespace landmarc::dds {
namespace {

TEST(StopSource, ARegistrationOutOfScopeIsNeverCalled) {
  StopSource stop;
  int calls = 0;
  {
    const auto registration = stop.on_stop([&calls] { ++calls; });
    EXPECT_EQ(stop.callbacks(), 1u);
  }
  EXPECT_EQ(stop.callbacks(), 0u);
  stop.request_stop();
  EXPECT_EQ(calls, 0);
}

TEST(StopSource, CallsEachLiveCallbackOnceAndLateOnesAtOnce) {
  StopSource stop;
  int a = 0, b = 0;
  auto ra = stop.on_stop([&a] { ++a; });
  auto rb = stop.on_stop([&b] { ++b; });
  rb.reset();
  stop.request_stop();
  stop.request_stop();
  EXPECT_EQ(a, 1);
  EXPECT_EQ(b, 0);
  int late = 0;
  const auto rl = stop.on_stop([&late] { ++late; });
  EXPECT_EQ(late, 1);
  // Moved registrations deregister once, from where they ended up.
  StopRegistration moved = std::move(ra);
  moved.reset();
  EXPECT_EQ(stop.callbacks(), 1u);
}

// A service whose DDS teardown never ends (as Fast DDS's can take minutes
// for a writer of 100,000 instances while a subscriber lags) still exits,
// with the code its run returned, once --exit-timeout has passed.
TEST(StopSource, AStuckTeardownEndsWithTheServicesCodeAfterTheExitTimeout) {
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    CLI::App app{"stuck teardown", "stuck"};
    CommonOptions options;
    add_common_options(app, options, false);
    const char* argv[] = {"stuck", "--exit-timeout", "0.5", "--log-level", "off"};
    const int code =
        run_service(app, 5, const_cast<char**>(argv), "test", options, [](StopSource& stop) {
          stop.teardown_started(3);
          std::this_thread::sleep_for(std::chrono::minutes(2));
          return 0;
        });
    _exit(code == 0 ? 4 : code);
  }
  // Generous: the bound is half a second; only "never" fails here.
  int status = 0;
  pid_t done = 0;
  const auto give_up = std::chrono::steady_clock::now() + std::chrono::seconds(60);
  while ((done = waitpid(child, &status, WNOHANG)) == 0 &&
         std::chrono::steady_clock::now() < give_up)
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  if (done == 0) {
    kill(child, SIGKILL);
    waitpid(child, &status, 0);
    FAIL() << "the process did not exit within 60 s of a teardown bounded at 0.5 s";
  }
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 3);
}

}  // namespace
}  // namespace landmarc::dds
