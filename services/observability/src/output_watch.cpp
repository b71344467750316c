#include "landmarc/observability/output_watch.hpp"

#include <fmt/format.h>

namespace landmarc::obs {

OutputWatch::OutputWatch(std::string what, double timeout_s, std::int64_t start_ns)
    : what_(std::move(what)), timeout_s_(timeout_s), last_change_ns_(start_ns) {}

std::optional<std::string> OutputWatch::check(std::uint64_t value, std::int64_t now_ns) {
  std::lock_guard lock(mutex_);
  if (value != last_value_) {
    last_value_ = value;
    last_change_ns_ = now_ns;
  }
  if (!(timeout_s_ > 0)) return std::nullopt;
  const double idle_s = static_cast<double>(now_ns - last_change_ns_) / 1e9;
  if (idle_s <= timeout_s_) return std::nullopt;
  return fmt::format("no new {} for {:.0f} s (stall timeout {:g} s; {} so far)", what_, idle_s,
                     timeout_s_, value);
}

}  // namespace landmarc::obs
