#pragma once
// The accuracy monitor's state on disk (--state FILE), so that a restart
// continues its figures instead of starting from nothing: the errors of
// every scope and, per tag, the newest estimate already counted (so the
// estimates DDS delivers again to a restarted subscriber are not counted
// twice). Written whole to FILE.tmp and renamed over FILE, so a crash leaves
// either the previous state or the new one. Errors are stored as hexadecimal
// floats: a restored error is the same double.

#include <cstdint>
#include <map>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace landmarc::monitor {

struct ScopeState {
  std::string name;
  std::vector<double> errors;  // a ring buffer once full: `next` is the oldest
  std::size_t next = 0;
  std::uint64_t stamp_ns = 0;
};

struct MonitorState {
  std::vector<ScopeState> scopes;
  std::map<std::string, std::uint64_t> newest_counted;  // tag -> stamp_ns
};

class StateError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws StateError with the reason (errno text) when it cannot be written.
void save_state(const std::string& path, const MonitorState& state);
// nullopt when `path` does not exist; StateError naming the file and line
// when it is not a state file.
std::optional<MonitorState> load_state(const std::string& path);

}  // namespace landmarc::monitor
