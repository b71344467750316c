// Stop callbacks are removed with their registration, so none runs after
// what it captures is gone.

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace landmarc::dds
