// The site loader on arbitrary bytes: a SiteError or a site, nothing else,
// and the same either way its tag lists are read.
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <optional>
#include <string>
#include <string_view>

#include "landmarc/site.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view json(reinterpret_cast<const char*>(data), size);
  // A reference grid or tracking generator may legitimately ask for 10
  // million tags: correct, but too slow for a fuzzing loop. Those sections
  // are covered by the unit tests; here they are left out.
  for (std::string_view key : {"grid", "Grid", "generator", "Generator"})
    if (json.find(key) != std::string_view::npos) return -1;
  // Read twice, the tag lists scanned and by protobuf alone: the same site
  // or the same error.
  auto read = [&](landmarc::TagListReading reading, std::string& error) {
    try {
      return std::optional(landmarc::parse_site(json, "fuzz.json", reading));
    } catch (const landmarc::SiteError& e) {
      error = e.what();
      return std::optional<landmarc::Site>();
    }
  };
  std::string scanned_error, protobuf_error;
  const auto site = read(landmarc::TagListReading::Scanned, scanned_error);
  const auto alone = read(landmarc::TagListReading::Protobuf, protobuf_error);
  if (site.has_value() != alone.has_value() || scanned_error != protobuf_error) __builtin_trap();
  if (!site) return 0;
  // Whatever loads satisfies the loader's promises.
  if (site->readers.empty()) __builtin_trap();
  for (const auto& t : site->reference_tags)
    if (!t.position) __builtin_trap();
  if (site->k < 1 || site->k > landmarc::kMaxK) __builtin_trap();
  auto same = [](const std::vector<landmarc::TagInfo>& a, const std::vector<landmarc::TagInfo>& b) {
    if (a.size() != b.size()) return false;
    for (std::size_t i = 0; i < a.size(); ++i) {
      if (a[i].id != b[i].id || a[i].position.has_value() != b[i].position.has_value() ||
          a[i].path != b[i].path || a[i].speed_mps != b[i].speed_mps)
        return false;
      if (a[i].position &&
          std::memcmp(a[i].position->data(), b[i].position->data(), 3 * sizeof(double)) != 0)
        return false;
    }
    return true;
  };
  if (!same(site->reference_tags, alone->reference_tags) ||
      !same(site->tracking_tags, alone->tracking_tags))
    __builtin_trap();
  return 0;
}
