#include "landmarc/hub_service/access.hpp"

#include <fmt/format.h>
#include <openssl/crypto.h>
#include <openssl/sha.h>

#include <fstream>
#include <stdexcept>

namespace landmarc::hub {

BearerTokens::Digest BearerTokens::digest(std::string_view token) {
  Digest d{};
  SHA256(reinterpret_cast<const unsigned char*>(token.data()), token.size(), d.data());
  return d;
}

void BearerTokens::load(const std::string& path, Grant grant) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(fmt::format("{}: cannot open token file", path));
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    while (!line.empty() && (line.back() == '\r' || line.back() == ' ' || line.back() == '\t'))
      line.pop_back();
    const auto first = line.find_first_not_of(" \t");
    if (first == std::string::npos || line[first] == '#') continue;
    const std::string_view token = std::string_view(line).substr(first);
    if (token.size() < kMinTokenLength || token.size() > kMaxTokenLength)
      throw std::invalid_argument(fmt::format("{}:{}: a token must have {}..{} characters", path, n,
                                              kMinTokenLength, kMaxTokenLength));
    for (unsigned char c : token)
      if (c <= 0x20 || c >= 0x7f)
        throw std::invalid_argument(
            fmt::format("{}:{}: a token is printable ASCII without spaces", path, n));
    entries_.emplace_back(digest(token), grant);
  }
}

Grant BearerTokens::check(std::string_view authorization) const {
  constexpr std::string_view kScheme = "Bearer ";
  if (authorization.size() <= kScheme.size() || authorization.size() > 512) return Grant::None;
  for (std::size_t i = 0; i < kScheme.size(); ++i)
    if (std::tolower(static_cast<unsigned char>(authorization[i])) !=
        std::tolower(static_cast<unsigned char>(kScheme[i])))
      return Grant::None;
  const Digest d = digest(authorization.substr(kScheme.size()));
  // Every entry is compared, so the time taken says nothing about which.
  Grant best = Grant::None;
  for (const auto& [digest, grant] : entries_)
    if (CRYPTO_memcmp(digest.data(), d.data(), d.size()) == 0 &&
        (best == Grant::None || grant == Grant::Write))
      best = grant;
  return best;
}

}  // namespace landmarc::hub
