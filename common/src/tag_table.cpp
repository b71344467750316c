#include "landmarc/tag_table.hpp"

namespace landmarc {

TagTable::TagTable(const Site& site) : reference_count_(site.reference_tags.size()) {
  ids_.reserve(site.reference_tags.size() + site.tracking_tags.size());
  lookup_.reserve(ids_.capacity());
  for (const auto& t : site.reference_tags) intern(t.id);
  for (const auto& t : site.tracking_tags) intern(t.id);
}

std::uint32_t TagTable::intern(std::string_view id) {
  auto it = lookup_.find(id);
  if (it != lookup_.end()) return it->second;
  auto index = static_cast<std::uint32_t>(ids_.size());
  ids_.emplace_back(id);
  lookup_.emplace(ids_.back(), index);
  return index;
}

std::optional<std::uint32_t> TagTable::find(std::string_view id) const {
  auto it = lookup_.find(id);
  if (it == lookup_.end()) return std::nullopt;
  return it->second;
}

}  // namespace landmarc
