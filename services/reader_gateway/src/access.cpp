#include "landmarc/gateway/access.hpp"

#include <arpa/inet.h>
#include <fmt/format.h>
#include <netinet/in.h>
#include <openssl/crypto.h>
#include <openssl/evp.h>

#include <algorithm>
#include <cerrno>
#include <charconv>
#include <cstring>
#include <fstream>

#include "landmarc/csv.hpp"
#include "landmarc/dds/node.hpp"

namespace landmarc::gateway {

namespace {

bool prefix_matches(const std::uint8_t* a, const std::uint8_t* b, int bits) {
  const int whole = bits / 8;
  if (std::memcmp(a, b, static_cast<std::size_t>(whole)) != 0) return false;
  const int rest = bits % 8;
  if (rest == 0) return true;
  const auto mask = static_cast<std::uint8_t>(0xff << (8 - rest));
  return (a[whole] & mask) == (b[whole] & mask);
}

}  // namespace

std::optional<Cidr> parse_cidr(std::string_view text, std::string* why) {
  auto fail = [&](std::string reason) -> std::optional<Cidr> {
    if (why) *why = std::move(reason);
    return std::nullopt;
  };
  const auto slash = text.find('/');
  const std::string address(text.substr(0, slash));
  Cidr c;
  c.family = address.find(':') != std::string::npos ? AF_INET6 : AF_INET;
  if (inet_pton(c.family, address.c_str(), c.bytes.data()) != 1)
    return fail("not an IPv4 or IPv6 address");
  const int max_prefix = c.family == AF_INET ? 32 : 128;
  c.prefix = max_prefix;
  if (slash != std::string_view::npos) {
    const auto bits = text.substr(slash + 1);
    const auto* end = bits.data() + bits.size();
    auto [ptr, ec] = std::from_chars(bits.data(), end, c.prefix);
    if (bits.empty() || ec != std::errc() || ptr != end || c.prefix < 0 || c.prefix > max_prefix)
      return fail(fmt::format("the prefix length must be 0..{}", max_prefix));
  }
  Cidr network = c;
  for (int i = 0; i < max_prefix / 8; ++i) {
    const int keep = std::clamp(c.prefix - i * 8, 0, 8);
    network.bytes[i] &= static_cast<std::uint8_t>(keep == 0 ? 0 : 0xff << (8 - keep));
  }
  if (network.bytes != c.bytes) {
    char buf[INET6_ADDRSTRLEN] = "";
    inet_ntop(c.family, network.bytes.data(), buf, sizeof buf);
    return fail(
        fmt::format("host bits set beyond /{} (did you mean {}/{}?)", c.prefix, buf, c.prefix));
  }
  return c;
}

AllowList::AllowList(const std::vector<std::string>& ranges) {
  for (const auto& r : ranges) {
    std::string why;
    auto c = parse_cidr(trim(r), &why);
    if (!c) throw dds::ConfigError(fmt::format("--allow: '{}' is not a CIDR range: {}", r, why));
    ranges_.push_back(*c);
  }
}

bool AllowList::allows(const sockaddr* peer) const {
  if (ranges_.empty()) return true;
  int family = peer->sa_family;
  const std::uint8_t* bytes = nullptr;
  if (family == AF_INET) {
    bytes = reinterpret_cast<const std::uint8_t*>(
        &reinterpret_cast<const sockaddr_in*>(peer)->sin_addr);
  } else if (family == AF_INET6) {
    const auto* a6 = &reinterpret_cast<const sockaddr_in6*>(peer)->sin6_addr;
    bytes = reinterpret_cast<const std::uint8_t*>(a6);
    if (IN6_IS_ADDR_V4MAPPED(a6)) {
      family = AF_INET;
      bytes += 12;
    }
  } else {
    return false;
  }
  for (const auto& r : ranges_)
    if (r.family == family && prefix_matches(bytes, r.bytes.data(), r.prefix)) return true;
  return false;
}

TokenTable::Digest TokenTable::digest(std::string_view token) {
  Digest d{};
  unsigned int size = 0;
  EVP_Digest(token.data(), token.size(), d.data(), &size, EVP_sha256(), nullptr);
  return d;
}

TokenTable TokenTable::load(const std::string& path, const Site& site) {
  std::ifstream in(path);
  if (!in)
    throw dds::ConfigError(
        fmt::format("--tokens: cannot read '{}': {}", path, std::strerror(errno)));
  TokenTable table;
  std::unordered_map<std::string, int> first_line;
  std::string raw;
  for (int n = 1; std::getline(in, raw); ++n) {
    const auto line = trim(raw);
    if (line.empty() || line.front() == '#') continue;
    auto error = [&](const std::string& what) {
      return dds::ConfigError(fmt::format("{}:{}: {}", path, n, what));
    };
    const auto comma = line.find(',');
    if (comma == std::string_view::npos) throw error("expected reader_id,token");
    const std::string reader(trim(line.substr(0, comma)));
    const auto token = trim(line.substr(comma + 1));
    if (reader.empty() || token.empty()) throw error("expected reader_id,token");
    const auto index = site.reader_index(reader);
    if (!index) throw error(fmt::format("reader '{}' is not in site '{}'", reader, site.name));
    if (auto [it, inserted] = first_line.try_emplace(reader, n); !inserted)
      throw error(
          fmt::format("reader '{}' is listed twice (first on line {})", reader, it->second));
    if (token.size() < kMinTokenLength)
      throw error(fmt::format("the token of reader '{}' is shorter than {} characters", reader,
                              kMinTokenLength));
    if (token.size() > kMaxTokenLength)
      throw error(fmt::format("the token of reader '{}' is longer than {} characters", reader,
                              kMaxTokenLength));
    for (const char ch : token)
      if (ch <= ' ' || ch > '~' || ch == ',')
        throw error(fmt::format(
            "the token of reader '{}' contains a space, a comma or a non-printable character",
            reader));
    table.entries_.emplace(reader, Entry{*index, digest(token)});
  }
  if (table.entries_.empty())
    throw dds::ConfigError(fmt::format("--tokens: '{}' lists no reader", path));
  return table;
}

std::optional<std::uint32_t> TokenTable::verify(std::string_view reader_id,
                                                std::string_view token) const {
  const Digest presented = digest(token);
  const auto it = entries_.find(std::string(reader_id));
  // Compare even for a reader without a token, so both failures take as long.
  static const Digest none{};
  const Digest& expected = it != entries_.end() ? it->second.digest : none;
  const bool equal = CRYPTO_memcmp(presented.data(), expected.data(), presented.size()) == 0;
  if (it == entries_.end() || !equal) return std::nullopt;
  return it->second.reader;
}

std::optional<std::uint32_t> TokenTable::identify(std::string_view token) const {
  const Digest presented = digest(token);
  std::optional<std::uint32_t> found;
  for (const auto& [id, e] : entries_)
    if (CRYPTO_memcmp(presented.data(), e.digest.data(), presented.size()) == 0) found = e.reader;
  return found;
}

bool is_auth_line(std::string_view line) {
  return line.substr(0, 4) == "AUTH" && (line.size() == 4 || line[4] == ' ' || line[4] == '\t');
}

bool parse_auth_line(std::string_view line, std::string_view& reader_id, std::string_view& token) {
  if (!is_auth_line(line)) return false;
  std::string_view words[3];
  std::size_t n = 0;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && (line[i] == ' ' || line[i] == '\t')) ++i;
    if (i == line.size()) break;
    const auto start = i;
    while (i < line.size() && line[i] != ' ' && line[i] != '\t') ++i;
    if (n == 3) return false;
    words[n++] = line.substr(start, i - start);
  }
  if (n != 3) return false;
  reader_id = words[1];
  token = words[2];
  return true;
}

}  // namespace landmarc::gateway
