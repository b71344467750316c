#include "landmarc/gateway/admission.hpp"

#include <fmt/format.h>

namespace landmarc::gateway {

std::size_t Admission::open_from(const std::string& address) const {
  const auto it = per_address_.find(address);
  return it == per_address_.end() ? 0 : it->second;
}

Admission::Decision Admission::decide(const sockaddr* peer, const std::string& address) const {
  Decision d;
  if (!allow_.allows(peer)) {
    d.refusal = Refusal::NotAllowed;
    d.why = "address not in --allow";
    return d;
  }
  const std::size_t mine = open_from(address);
  if (mine >= max_per_address_) {
    d.refusal = Refusal::AddressLimit;
    d.why =
        fmt::format("{} connections open from {} (--max-connections-per-address)", mine, address);
    return d;
  }
  if (open_ < max_total_) return d;
  // Full: make room when another address holds more connections than this one.
  const std::string* busiest = nullptr;
  std::size_t most = 0;
  for (const auto& [a, n] : per_address_)
    if (n > most || (n == most && busiest && a < *busiest)) busiest = &a, most = n;
  if (busiest && most > mine) {
    d.evict_from = *busiest;
    return d;
  }
  d.refusal = Refusal::ConnectionLimit;
  d.why = fmt::format("{} connections open (--max-connections)", open_);
  return d;
}

void Admission::opened(const std::string& address) {
  ++per_address_[address];
  ++open_;
}

void Admission::closed(const std::string& address) {
  if (auto it = per_address_.find(address); it != per_address_.end()) {
    if (--it->second == 0) per_address_.erase(it);
    --open_;
  }
}

}  // namespace landmarc::gateway
