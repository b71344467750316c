// The accuracy monitor's state file: exact round trip, atomic replacement,
// and a clear error naming file and line for anything else.

#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <fstream>

#include "landmarc/monitor/seen_estimates.hpp"
#include "landmarc/monitor/state_file.hpp"
#include "process.hpp"

namespace landmarc::monitor {
namespace {

namespace fs = std::filesystem;

TEST(MonitorState, RoundTripsEveryErrorBitForBit) {
  const auto dir = test::scratch_dir("monitor-state");
  const auto path = (dir / "state").string();
  EXPECT_FALSE(load_state(path));  // none yet
  MonitorState s;
  s.scopes.push_back({"all", {0.1, 1.0 / 3.0, std::nextafter(2.0, 3.0), 0.0}, 2, 123456789});
  s.scopes.push_back({"tag with spaces", {5e-324, 1e300}, 0, 7});
  s.scopes.push_back({"empty", {}, 0, 0});
  s.newest_counted = {{"T1", 900}, {"tag with spaces", 7}};
  save_state(path, s);
  EXPECT_FALSE(fs::exists(path + ".tmp"));
  const auto back = load_state(path);
  ASSERT_TRUE(back);
  ASSERT_EQ(back->scopes.size(), 3u);
  for (std::size_t i = 0; i < 3; ++i) {
    EXPECT_EQ(back->scopes[i].name, s.scopes[i].name);
    EXPECT_EQ(back->scopes[i].errors, s.scopes[i].errors);  // exact doubles
    EXPECT_EQ(back->scopes[i].next, s.scopes[i].next);
    EXPECT_EQ(back->scopes[i].stamp_ns, s.scopes[i].stamp_ns);
  }
  EXPECT_EQ(back->newest_counted, s.newest_counted);
  // Saving again replaces the file as a whole.
  s.scopes.resize(1);
  save_state(path, s);
  EXPECT_EQ(load_state(path)->scopes.size(), 1u);
}

TEST(MonitorState, NamesTheFileAndLineOfAnythingElse) {
  const auto dir = test::scratch_dir("monitor-state-bad");
  auto expect_error = [&](const std::string& text, const std::string& where) {
    const auto path = (dir / "state").string();
    std::ofstream(path) << text;
    try {
      load_state(path);
      ADD_FAILURE() << "accepted: " << text;
    } catch (const StateError& e) {
      EXPECT_NE(std::string(e.what()).find(path + ":" + where), std::string::npos) << e.what();
    }
  };
  expect_error("hello\n", "1");
  expect_error("landmarc-monitor-state 1\nscope 1 0 2 all\n0x1p+0\n", "3");  // 1 of 2 errors
  expect_error("landmarc-monitor-state 1\nscope 1 0 1 all\nnan\n", "3");
  expect_error("landmarc-monitor-state 1\nscope 1 5 1 all\n0x1p+0\n", "2");  // next past the end
  expect_error("landmarc-monitor-state 1\nnewest x T1\n", "2");
  expect_error("landmarc-monitor-state 1\nsomething else\n", "2");
}

TEST(MonitorState, AnUnwritablePlaceIsAnErrorWithTheReason) {
  MonitorState s;
  try {
    save_state("/nonexistent-dir/state", s);
    FAIL() << "saved into a folder that does not exist";
  } catch (const StateError& e) {
    EXPECT_NE(std::string(e.what()).find("No such file"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace landmarc::monitor

namespace landmarc::monitor {
namespace {

// Beyond its capacity the monitor forgets the estimate it counted longest
// ago, not the one with the smallest tag id: a redelivered recent estimate
// of tag "A" is still known, an old one of "B" is forgotten.
TEST(SeenEstimates, ForgetsTheOldestNotTheSmallest) {
  SeenEstimates seen(2);
  EXPECT_TRUE(seen.first_time("B", 1));
  EXPECT_TRUE(seen.first_time("A", 2));
  EXPECT_TRUE(seen.first_time("C", 3));
  EXPECT_EQ(seen.size(), 2u);
  EXPECT_FALSE(seen.first_time("A", 2));  // recent: still a duplicate
  EXPECT_FALSE(seen.first_time("C", 3));
  EXPECT_TRUE(seen.first_time("B", 1));  // the oldest was forgotten
}

}  // namespace
}  // namespace landmarc::monitor
