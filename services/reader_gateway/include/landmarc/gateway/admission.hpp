#pragma once
// Which new TCP connection the listener takes: the address allow-list, a
// limit per peer address and one in total. When the total is reached, a
// connection from an address with fewer connections than the busiest one
// still gets in, and the listener closes the least recently active
// connection of the busiest address to make room: however many addresses
// an attacker holds connections from, a reader from a fresh address can
// always connect. Pure bookkeeping, no sockets.

#include <cstddef>
#include <optional>
#include <string>
#include <unordered_map>

#include "landmarc/gateway/access.hpp"
#include "landmarc/gateway/counters.hpp"

namespace landmarc::gateway {

class Admission {
 public:
  Admission(AllowList allow, std::size_t max_total, std::size_t max_per_address)
      : allow_(std::move(allow)), max_total_(max_total), max_per_address_(max_per_address) {}

  struct Decision {
    std::optional<Refusal> refusal;  // set: close the new connection
    std::string why;                 // for the log
    std::string evict_from;          // non-empty: close one connection of this address first
  };
  // `peer` for the allow-list; `address` is its numeric form (IPv4-mapped
  // IPv6 as IPv4).
  Decision decide(const sockaddr* peer, const std::string& address) const;
  void opened(const std::string& address);
  void closed(const std::string& address);
  std::size_t open() const { return open_; }
  std::size_t open_from(const std::string& address) const;
  const AllowList& allow() const { return allow_; }

 private:
  AllowList allow_;
  std::size_t max_total_;
  std::size_t max_per_address_;
  std::size_t open_ = 0;
  std::unordered_map<std::string, std::size_t> per_address_;
};

}  // namespace landmarc::gateway
