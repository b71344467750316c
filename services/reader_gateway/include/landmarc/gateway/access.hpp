#pragma once
// Who may deliver detections to the gateway's TCP ingest: an allow-list of
// reader addresses (CIDR ranges) and a shared token per reader. No sockets
// here beyond address matching, so both can be tested without a network.

#include <sys/socket.h>

#include <array>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <unordered_map>
#include <vector>

#include "landmarc/site.hpp"

namespace landmarc::gateway {

// An IPv4 or IPv6 address range, e.g. 10.0.0.0/8 or ::1/128.
struct Cidr {
  int family = 0;                        // AF_INET or AF_INET6
  std::array<std::uint8_t, 16> bytes{};  // network order; IPv4 uses the first 4
  int prefix = 0;                        // leading bits that must match
};

// Parses "ADDRESS/PREFIX" or a bare address (a single host). Host bits set
// beyond the prefix are an error, as a typo there would widen or narrow the
// range silently. On failure returns nullopt and says why in `why`.
std::optional<Cidr> parse_cidr(std::string_view text, std::string* why = nullptr);

class AllowList {
 public:
  AllowList() = default;
  // Throws dds::ConfigError naming --allow and the offending value.
  explicit AllowList(const std::vector<std::string>& ranges);
  bool empty() const { return ranges_.empty(); }
  std::size_t size() const { return ranges_.size(); }
  // Everything is allowed when the list is empty. IPv4-mapped IPv6 peers
  // (dual-stack listeners) are matched as IPv4.
  bool allows(const sockaddr* peer) const;

 private:
  std::vector<Cidr> ranges_;
};

// Reader id -> token, read from a file of `reader_id,token` lines. Only
// SHA-256 digests of the tokens are kept, so they are compared in constant
// time and at a fixed length.
class TokenTable {
 public:
  static constexpr std::size_t kMinTokenLength = 16;
  static constexpr std::size_t kMaxTokenLength = 256;

  TokenTable() = default;
  // Throws dds::ConfigError naming file:line. Reader ids must be in the
  // site; tokens are 16..256 printable characters without spaces or commas.
  // The tokens themselves never appear in an error message.
  static TokenTable load(const std::string& path, const Site& site);

  // The reader's site index when `token` is its token.
  std::optional<std::uint32_t> verify(std::string_view reader_id, std::string_view token) const;
  // The reader whose token `token` is (HTTP bearer tokens name no reader).
  // Compares with every entry, so the time taken does not depend on which.
  std::optional<std::uint32_t> identify(std::string_view token) const;
  std::size_t size() const { return entries_.size(); }

 private:
  using Digest = std::array<unsigned char, 32>;
  struct Entry {
    std::uint32_t reader;
    Digest digest;
  };
  static Digest digest(std::string_view token);
  std::unordered_map<std::string, Entry> entries_;
};

// Splits a text-protocol `AUTH reader_id token` line (already trimmed).
// Returns false when the line is not of that form.
bool parse_auth_line(std::string_view line, std::string_view& reader_id, std::string_view& token);
// True for a line that starts with the AUTH keyword, well-formed or not.
bool is_auth_line(std::string_view line);

}  // namespace landmarc::gateway
