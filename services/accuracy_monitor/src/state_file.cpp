#include "landmarc/monitor/state_file.hpp"

#include <fmt/format.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

namespace landmarc::monitor {

namespace {

constexpr const char* kHeader = "landmarc-monitor-state 1";

// Names go last on their line; one with a line break cannot be stored.
bool storable(const std::string& name) {
  return !name.empty() && name.find_first_of("\r\n") == std::string::npos;
}

}  // namespace

void save_state(const std::string& path, const MonitorState& state) {
  const std::string tmp = path + ".tmp";
  std::FILE* f = std::fopen(tmp.c_str(), "w");
  if (!f) throw StateError(fmt::format("cannot write '{}': {}", tmp, std::strerror(errno)));
  bool ok = std::fprintf(f, "%s\n", kHeader) > 0;
  for (const auto& s : state.scopes) {
    if (!storable(s.name)) continue;
    ok = ok &&
         std::fprintf(f, "scope %llu %zu %zu %s\n", static_cast<unsigned long long>(s.stamp_ns),
                      s.next, s.errors.size(), s.name.c_str()) > 0;
    for (std::size_t i = 0; ok && i < s.errors.size(); ++i)
      ok = std::fprintf(f, i + 1 < s.errors.size() ? "%a " : "%a", s.errors[i]) > 0;
    ok = ok && std::fputc('\n', f) != EOF;
  }
  for (const auto& [tag, stamp] : state.newest_counted)
    if (storable(tag))
      ok = ok && std::fprintf(f, "newest %llu %s\n", static_cast<unsigned long long>(stamp),
                              tag.c_str()) > 0;
  ok = std::fflush(f) == 0 && ok;
  const int err = errno;
  if (std::fclose(f) != 0 || !ok) {
    std::remove(tmp.c_str());
    throw StateError(fmt::format("cannot write '{}': {}", tmp, std::strerror(err ? err : EIO)));
  }
  if (std::rename(tmp.c_str(), path.c_str()) != 0) {
    const int rename_err = errno;
    std::remove(tmp.c_str());
    throw StateError(fmt::format("cannot replace '{}': {}", path, std::strerror(rename_err)));
  }
}

std::optional<MonitorState> load_state(const std::string& path) {
  if (!std::filesystem::exists(path)) return std::nullopt;
  std::ifstream in(path);
  if (!in) throw StateError(fmt::format("cannot read '{}'", path));
  auto bad = [&](std::size_t line, const std::string& why) {
    return StateError(fmt::format("{}:{}: not a monitor state file ({})", path, line, why));
  };
  std::string line;
  std::size_t n = 1;
  if (!std::getline(in, line) || line != kHeader) throw bad(1, "no header");
  MonitorState state;
  while (std::getline(in, line)) {
    ++n;
    std::istringstream fields(line);
    std::string kind;
    fields >> kind;
    if (kind == "scope") {
      ScopeState s;
      std::size_t count = 0;
      if (!(fields >> s.stamp_ns >> s.next >> count) || fields.get() != ' ')
        throw bad(n, "scope line");
      std::getline(fields, s.name);
      if (s.name.empty() || (count && s.next >= count)) throw bad(n, "scope line");
      std::string values;
      if (!std::getline(in, values)) throw bad(n + 1, "errors missing");
      ++n;
      std::istringstream vs(values);
      std::string v;
      while (vs >> v) {
        char* end = nullptr;
        const double e = std::strtod(v.c_str(), &end);
        if (*end != '\0' || !(e >= 0)) throw bad(n, fmt::format("error '{}'", v));
        s.errors.push_back(e);
      }
      if (s.errors.size() != count)
        throw bad(n, fmt::format("{} errors, {} announced", s.errors.size(), count));
      state.scopes.push_back(std::move(s));
    } else if (kind == "newest") {
      std::uint64_t stamp = 0;
      std::string tag;
      if (!(fields >> stamp) || fields.get() != ' ' || !std::getline(fields, tag) || tag.empty())
        throw bad(n, "newest line");
      state.newest_counted[tag] = stamp;
    } else if (!line.empty()) {
      throw bad(n, fmt::format("unknown line '{}'", line.substr(0, 40)));
    }
  }
  return state;
}

}  // namespace landmarc::monitor
