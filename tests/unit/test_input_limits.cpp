#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "landmarc/input_limits.hpp"

namespace landmarc {
namespace {

TEST(InputLimits, PhysicalRangeOfEachSignal) {
  EXPECT_TRUE(physical_range(SignalKind::PowerLevel).contains(1));
  EXPECT_TRUE(physical_range(SignalKind::PowerLevel).contains(8));
  EXPECT_FALSE(physical_range(SignalKind::PowerLevel).contains(0.5));
  EXPECT_FALSE(physical_range(SignalKind::PowerLevel).contains(9));
  EXPECT_TRUE(physical_range(SignalKind::RssiDbm).contains(-150));
  EXPECT_TRUE(physical_range(SignalKind::RssiDbm).contains(30));
  EXPECT_FALSE(physical_range(SignalKind::RssiDbm).contains(1e308));
  EXPECT_FALSE(physical_range(SignalKind::RssiDbm).contains(-151));
  EXPECT_FALSE(physical_range(SignalKind::RssiDbm).contains(std::nan("")));
  EXPECT_FALSE(
      physical_range(SignalKind::RssiDbm).contains(-std::numeric_limits<double>::infinity()));
}

TEST(InputLimits, EscapesControlCharactersAndCutsLongText) {
  EXPECT_EQ(escape_for_log("REF01"), "REF01");
  EXPECT_EQ(escape_for_log("a\x1b[2Jb\r\n"), "a\\x1b[2Jb\\x0d\\x0a");
  EXPECT_EQ(escape_for_log("back\\slash"), "back\\x5cslash");
  EXPECT_EQ(escape_for_log(std::string_view("\0\x7f\xff", 3)), "\\x00\\x7f\\xff");
  EXPECT_EQ(escape_for_log("abcdef", 3), "abc...");
}

}  // namespace
}  // namespace landmarc
