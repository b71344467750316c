#pragma once
// Shared by the integration tests: where things are, and how to compare two
// estimates files.

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <string>

#include "landmarc/csv.hpp"
#include "process.hpp"

namespace landmarc::test {

inline std::string service(const std::string& name) {
  return std::string(LANDMARC_SERVICE_DIR) + "/" + name;
}

// Runs to completion (for `landmarc locate` and friends); returns the status.
inline int run(const std::string& exe, const std::vector<std::string>& args,
               const std::filesystem::path& log, double timeout_s = 120) {
  Process p(exe, args, log);
  auto status = p.wait(std::chrono::duration<double>(timeout_s));
  return status.value_or(-1);
}

// Every estimate of `expected` is in `actual` with the same position to
// 1e-9 m and the same neighbours, and nothing else is.
inline void expect_same_estimates(const std::filesystem::path& expected_csv,
                                  const std::filesystem::path& actual_csv) {
  const auto expected = read_estimates(expected_csv).estimates;
  const auto actual = read_estimates(actual_csv).estimates;
  auto key = [](const Estimate& e) {
    return std::make_pair(static_cast<long long>(std::llround(e.window_start_s * 1e6)), e.tag_id);
  };
  std::map<std::pair<long long, std::string>, const Estimate*> by_key;
  for (const auto& e : actual) by_key[key(e)] = &e;
  ASSERT_FALSE(expected.empty());
  EXPECT_EQ(actual.size(), expected.size());
  std::size_t mismatches = 0;
  for (const auto& e : expected) {
    auto it = by_key.find(key(e));
    if (it == by_key.end()) {
      ADD_FAILURE() << "missing estimate: window " << e.window_start_s << " tag " << e.tag_id;
      if (++mismatches > 10) return;
      continue;
    }
    const Estimate& a = *it->second;
    EXPECT_NEAR(a.position.x(), e.position.x(), 1e-9) << e.tag_id << " @ " << e.window_start_s;
    EXPECT_NEAR(a.position.y(), e.position.y(), 1e-9) << e.tag_id << " @ " << e.window_start_s;
    EXPECT_NEAR(a.position.z(), e.position.z(), 1e-9) << e.tag_id << " @ " << e.window_start_s;
    EXPECT_EQ(a.neighbors, e.neighbors) << e.tag_id << " @ " << e.window_start_s;
  }
}

}  // namespace landmarc::test
