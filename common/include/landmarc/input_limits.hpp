#pragma once
// Limits every ingest path applies to untrusted input: the physical range of
// a signal value, and the escaping of ids before they reach a log line.

#include <string>
#include <string_view>

#include "landmarc/site.hpp"

namespace landmarc {

// Closed interval of values a real reader can report for `kind`. Power levels
// are the RF Code ranges 1 (strongest) ... 8 (weakest); RSSI covers every
// radio this system reads (-150 dBm is below any receiver's noise floor,
// +30 dBm above any legal transmitter at zero distance).
struct ValueRange {
  double min;
  double max;
  bool contains(double v) const { return v >= min && v <= max; }  // false for NaN
};

inline constexpr ValueRange kRssiDbmRange{-150.0, 30.0};
inline constexpr ValueRange kPowerLevelRange{1.0, 8.0};

constexpr ValueRange physical_range(SignalKind kind) {
  return kind == SignalKind::PowerLevel ? kPowerLevelRange : kRssiDbmRange;
}

// `text` with control characters, backslash, DEL and bytes >= 0x80 written as
// \xHH, so a hostile id cannot move the cursor, forge a log line or break a
// terminal. At most `max_length` input bytes are shown; longer input ends in
// "...".
std::string escape_for_log(std::string_view text, std::size_t max_length = 64);

}  // namespace landmarc
