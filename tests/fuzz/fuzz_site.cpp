// The site loader on arbitrary bytes: a SiteError or a site, nothing else.
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "landmarc/site.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  const std::string_view json(reinterpret_cast<const char*>(data), size);
  // A reference grid or tracking generator may legitimately ask for 10
  // million tags: correct, but too slow for a fuzzing loop. Those sections
  // are covered by the unit tests; here they are left out.
  for (std::string_view key : {"grid", "Grid", "generator", "Generator"})
    if (json.find(key) != std::string_view::npos) return -1;
  try {
    const landmarc::Site site = landmarc::parse_site(json, "fuzz.json");
    // Whatever loads satisfies the loader's promises.
    if (site.readers.empty()) __builtin_trap();
    for (const auto& t : site.reference_tags)
      if (!t.position) __builtin_trap();
    if (site.k < 1 || site.k > landmarc::kMaxK) __builtin_trap();
  } catch (const landmarc::SiteError&) {
  }
  return 0;
}
