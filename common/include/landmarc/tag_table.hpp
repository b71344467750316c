#pragma once
// Dense numbering of tag ids: reference tags first (in site order, so an
// index below reference_count() is a reference tag's site index), then the
// site's tracking tags, then ids first seen in the data.

#include <cstdint>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "landmarc/site.hpp"

namespace landmarc {

class TagTable {
 public:
  explicit TagTable(const Site& site);

  std::uint32_t intern(std::string_view id);
  std::optional<std::uint32_t> find(std::string_view id) const;
  const std::string& id(std::uint32_t index) const { return ids_[index]; }
  std::size_t size() const { return ids_.size(); }
  std::size_t reference_count() const { return reference_count_; }
  bool is_reference(std::uint32_t index) const { return index < reference_count_; }

 private:
  struct Hash {
    using is_transparent = void;
    std::size_t operator()(std::string_view s) const { return std::hash<std::string_view>{}(s); }
  };
  std::vector<std::string> ids_;
  std::unordered_map<std::string, std::uint32_t, Hash, std::equal_to<>> lookup_;
  std::size_t reference_count_;
};

}  // namespace landmarc
