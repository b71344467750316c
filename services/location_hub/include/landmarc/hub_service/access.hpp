#pragma once
// Who may use the hub's API: bearer tokens from files, one per line, either
// read-write (--token-file) or read-only (--read-token-file). Only SHA-256
// digests are kept, compared in constant time.

#include <array>
#include <string>
#include <string_view>
#include <vector>

namespace landmarc::hub {

enum class Grant { None, Read, Write };

class BearerTokens {
 public:
  static constexpr std::size_t kMinTokenLength = 16;
  static constexpr std::size_t kMaxTokenLength = 256;

  // Throws std::invalid_argument naming file:line (never the token).
  void load(const std::string& path, Grant grant);
  bool empty() const { return entries_.empty(); }
  std::size_t size() const { return entries_.size(); }
  // What `authorization` (the whole header value, "Bearer TOKEN") grants.
  Grant check(std::string_view authorization) const;

 private:
  using Digest = std::array<unsigned char, 32>;
  static Digest digest(std::string_view token);
  std::vector<std::pair<Digest, Grant>> entries_;
};

}  // namespace landmarc::hub
