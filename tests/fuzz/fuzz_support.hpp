#pragma once
// What the fuzz targets share: a small site to check readers and tags against.

#include "landmarc/site.hpp"

namespace landmarc::fuzz {

// Readers R1, R2; reference tag A; tracking tag T.
inline const Site& small_site(SignalKind signal) {
  static const Site power = parse_site(
      R"({"signal":"POWER_LEVEL","readers":[{"id":"R1"},{"id":"R2"}],
          "reference_tags":[{"id":"A","position":{"x":0,"y":0}}],"tracking_tags":[{"id":"T"}]})",
      "fuzz-site.json");
  static const Site rssi = [] {
    Site s = power;
    s.signal = SignalKind::RssiDbm;
    s.missing_value = -110;
    s.index();
    return s;
  }();
  return signal == SignalKind::PowerLevel ? power : rssi;
}

}  // namespace landmarc::fuzz
