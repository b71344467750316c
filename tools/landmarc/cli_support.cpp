#include <fmt/format.h>
#include <unistd.h>

#include <charconv>
#include <cmath>
#include <filesystem>

#include "commands.hpp"
#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/csv.hpp"
#include "landmarc/site.hpp"

namespace landmarc::cli {

// Where the service executables are: beside this one, in the build tree's
// bin/, or on PATH.
std::string find_service(const std::string& name) {
  std::error_code ec;
  const std::filesystem::path self = std::filesystem::read_symlink("/proc/self/exe", ec);
  std::vector<std::filesystem::path> candidates;
  if (!ec) {
    candidates.push_back(self.parent_path() / name);
    candidates.push_back(self.parent_path().parent_path() / "bin" / name);
    candidates.push_back(self.parent_path().parent_path().parent_path() / "bin" / name);
  }
#ifdef LANDMARC_SERVICE_DIR
  candidates.push_back(std::filesystem::path(LANDMARC_SERVICE_DIR) / name);
#endif
  for (const auto& c : candidates)
    if (std::filesystem::is_regular_file(c, ec) && ::access(c.c_str(), X_OK) == 0)
      return c.string();
  return name;  // execvp searches PATH
}

std::vector<int> parse_k_list(const std::string& text) {
  std::vector<int> out;
  std::size_t start = 0;
  while (start <= text.size()) {
    auto end = text.find(',', start);
    if (end == std::string::npos) end = text.size();
    auto part = trim(std::string_view(text).substr(start, end - start));
    int k = 0;
    auto [p, ec] = std::from_chars(part.data(), part.data() + part.size(), k);
    if (part.empty() || ec != std::errc() || p != part.data() + part.size())
      throw UsageError(fmt::format("--k: '{}' is not a whole number", part));
    if (k < 1 || k > kMaxK) throw UsageError(fmt::format("--k: {} is outside 1..{}", k, kMaxK));
    out.push_back(k);
    start = end + 1;
  }
  return out;
}

std::optional<double> checked_window(const std::optional<double>& w) {
  if (w && !(std::isfinite(*w) && *w > 0))
    throw UsageError(fmt::format("--window: must be a positive number of seconds, got {}", *w));
  return w;
}

std::vector<std::string> parse_algorithm_list(const std::string& text) {
  std::vector<std::string> out;
  std::size_t start = 0;
  while (start <= text.size()) {
    auto end = text.find(',', start);
    if (end == std::string::npos) end = text.size();
    std::string name(trim(std::string_view(text).substr(start, end - start)));
    if (!algorithms::find_algorithm(name))
      throw UsageError(fmt::format("--algorithm: unknown algorithm '{}' (known: {})", name,
                                   algorithms::algorithm_names()));
    out.push_back(std::move(name));
    start = end + 1;
  }
  return out;
}

void check_algorithm(const std::string& name) {
  if (parse_algorithm_list(name).size() != 1)
    throw UsageError("--algorithm: takes a single algorithm here");
}

}  // namespace landmarc::cli
