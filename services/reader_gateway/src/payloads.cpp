#include "landmarc/gateway/payloads.hpp"

#include <fmt/format.h>

#include <charconv>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>

#include "landmarc/csv.hpp"
#include "landmarc/dds/node.hpp"

namespace landmarc::gateway {

using Json = nlohmann::json;

std::optional<PayloadFormat> parse_payload_format(std::string_view name) {
  if (name == "espresense") return PayloadFormat::Espresense;
  if (name == "ruuvi") return PayloadFormat::Ruuvi;
  if (name == "minew") return PayloadFormat::Minew;
  if (name == "landmarc") return PayloadFormat::Landmarc;
  return std::nullopt;
}

std::string_view to_string(PayloadFormat f) {
  switch (f) {
    case PayloadFormat::Espresense:
      return "espresense";
    case PayloadFormat::Ruuvi:
      return "ruuvi";
    case PayloadFormat::Minew:
      return "minew";
    case PayloadFormat::Landmarc:
      return "landmarc";
  }
  return "?";
}

void IdMap::learn_site(const Site& site) {
  for (const auto& t : site.reference_tags) site_tags_.insert(t.id);
  for (const auto& t : site.tracking_tags) site_tags_.insert(t.id);
}

bool IdMap::known_tag(std::string_view id) const { return site_tags_.find(id) != site_tags_.end(); }

void IdMap::add(std::string external, std::string site_id) {
  ids_.insert_or_assign(std::move(external), std::move(site_id));
}

std::string_view IdMap::map(std::string_view external) const {
  const auto it = ids_.find(external);
  return it == ids_.end() ? external : std::string_view(it->second);
}

IdMap IdMap::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw dds::ConfigError(fmt::format("--id-map: cannot read '{}'", path));
  IdMap map;
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    const auto t = trim(line);
    if (t.empty() || t.front() == '#') continue;
    const auto comma = t.find(',');
    const auto external = comma == t.npos ? std::string_view{} : trim(t.substr(0, comma));
    const auto id = comma == t.npos ? std::string_view{} : trim(t.substr(comma + 1));
    if (external.empty() || id.empty() || external.size() > kMaxIdLength ||
        id.size() > kMaxIdLength)
      throw dds::ConfigError(fmt::format(
          "{}:{}: expected external_id,site_id (ids of 1 to {} bytes)", path, n, kMaxIdLength));
    if (map.ids_.count(external))
      throw dds::ConfigError(fmt::format("{}:{}: '{}' is mapped twice", path, n, external));
    map.add(std::string(external), std::string(id));
  }
  return map;
}

namespace {

// The LANDMARC array as bridges send it in bulk, without building a JSON
// document: flat objects of reader_id, tag_id (plain strings), value and
// time_s (numbers) and other string or number members. Anything else — an
// escape, a byte above 0x7f, a nested value, a missing or repeated field, a
// number out of range — returns false and the general parser decides, so
// both give the same detections and the same rejects.
class LandmarcScanner {
 public:
  struct Item {
    std::string_view reader, tag;
    double value = 0;
    std::optional<double> time_s;
  };
  explicit LandmarcScanner(std::string_view s) : s_(s) {}

  bool scan(std::vector<Item>& items) {
    items.clear();
    ws();
    if (peek() == '{') {
      if (!object(items)) return false;
    } else if (peek() == '[') {
      ++i_;
      ws();
      if (peek() == ']') {
        ++i_;
      } else {
        while (true) {
          ws();
          if (peek() != '{' || !object(items)) return false;
          ws();
          if (peek() == ',') {
            ++i_;
            continue;
          }
          if (peek() != ']') return false;
          ++i_;
          break;
        }
      }
    } else {
      return false;
    }
    ws();
    return i_ == s_.size();
  }

 private:
  char peek() const { return i_ < s_.size() ? s_[i_] : '\0'; }
  void ws() {
    while (i_ < s_.size() && (s_[i_] == ' ' || s_[i_] == '\t' || s_[i_] == '\n' || s_[i_] == '\r'))
      ++i_;
  }
  bool string(std::string_view& out) {
    if (peek() != '"') return false;
    const auto start = ++i_;
    while (i_ < s_.size()) {
      const auto c = static_cast<unsigned char>(s_[i_]);
      if (c == '"') {
        out = s_.substr(start, i_ - start);
        ++i_;
        return true;
      }
      if (c == '\\' || c < 0x20 || c >= 0x80) return false;
      ++i_;
    }
    return false;
  }
  bool number(double& out) {
    const auto start = i_;
    bool integer = true;
    if (peek() == '-') ++i_;
    if (peek() == '0') {
      ++i_;
    } else if (peek() >= '1' && peek() <= '9') {
      while (peek() >= '0' && peek() <= '9') ++i_;
    } else {
      return false;
    }
    if (peek() == '.') {
      integer = false;
      ++i_;
      if (!(peek() >= '0' && peek() <= '9')) return false;
      while (peek() >= '0' && peek() <= '9') ++i_;
    }
    if (peek() == 'e' || peek() == 'E') {
      integer = false;
      ++i_;
      if (peek() == '+' || peek() == '-') ++i_;
      if (!(peek() >= '0' && peek() <= '9')) return false;
      while (peek() >= '0' && peek() <= '9') ++i_;
    }
    const auto r = std::from_chars(s_.data() + start, s_.data() + i_, out);
    if (r.ec != std::errc() || r.ptr != s_.data() + i_ || !std::isfinite(out)) return false;
    if (integer && out == 0) out = 0;  // "-0" is the integer 0, as for the JSON parser
    return true;
  }
  bool object(std::vector<Item>& items) {
    ++i_;  // '{'
    Item item;
    bool reader = false, tag = false, value = false;
    ws();
    if (peek() == '}') return false;  // no fields: the general parser's MissingField
    while (true) {
      std::string_view key, text;
      double number_value = 0;
      ws();
      if (!string(key)) return false;
      ws();
      if (peek() != ':') return false;
      ++i_;
      ws();
      const bool is_string = peek() == '"';
      if (is_string ? !string(text) : !number(number_value)) return false;
      if (key == "reader_id" || key == "tag_id") {
        bool& seen = key == "reader_id" ? reader : tag;
        if (seen || !is_string) return false;
        seen = true;
        (key == "reader_id" ? item.reader : item.tag) = text;
      } else if (key == "value" || key == "time_s") {
        if (is_string) return false;
        if (key == "value") {
          if (value) return false;
          value = true;
          item.value = number_value;
        } else {
          if (item.time_s) return false;
          item.time_s = number_value;
        }
      }
      ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      if (peek() != '}') return false;
      ++i_;
      break;
    }
    if (!reader || !tag || !value) return false;
    items.push_back(item);
    return true;
  }

  std::string_view s_;
  std::size_t i_ = 0;
};

// One decoded payload's context: where detections and rejects go.
struct Decoder {
  const Site& site;
  const IdMap& ids;
  double receive_s;
  DecodeResult& out;

  void reject(Reject r, std::string id = {}) { out.rejects.emplace_back(r, std::move(id)); }

  // A number, or a string holding one (Ruuvi sends times as strings).
  static std::optional<double> number(const Json& j) {
    if (j.is_number()) return j.get<double>();
    if (j.is_string()) return parse_finite(j.get_ref<const std::string&>());
    return std::nullopt;
  }

  // reader/tag through the id map; false (and counted) when either is not
  // known.
  bool resolve(std::string_view reader_ext, std::string_view tag_ext, bool tag_must_be_known,
               RawDetection& d) {
    if (reader_ext.empty() || reader_ext.size() > kMaxIdLength || tag_ext.empty() ||
        tag_ext.size() > kMaxIdLength) {
      reject(Reject::EmptyId);
      return false;
    }
    const auto reader = site.reader_index(ids.map(reader_ext));
    if (!reader) {
      reject(Reject::UnknownReader, std::string(reader_ext));
      return false;
    }
    const auto tag = ids.map(tag_ext);
    if (tag_must_be_known && !ids.known_tag(tag)) {
      reject(Reject::UnknownTag, std::string(tag_ext));
      return false;
    }
    d.reader = *reader;
    d.tag_id.assign(tag);
    return true;
  }

  // `rssi` (or `value`) of an object, and its time field when present.
  bool value_and_time(const Json& o, const char* value_key, const char* time_key, RawDetection& d) {
    const auto v = o.find(value_key);
    if (v == o.end() || v->is_null()) {
      reject(Reject::MissingField);
      return false;
    }
    if (!v->is_number()) {
      reject(Reject::WrongType);
      return false;
    }
    d.value = v->get<double>();
    if (!std::isfinite(d.value)) {
      reject(Reject::BadValue);
      return false;
    }
    d.time_s = receive_s;
    if (time_key) {
      if (const auto t = o.find(time_key); t != o.end() && !t->is_null()) {
        const auto ts = number(*t);
        if (!ts) {
          reject(t->is_string() ? Reject::BadTime : Reject::WrongType);
          return false;
        }
        d.time_s = *ts;
      }
    }
    return true;
  }

  // The last two topic levels: .../<a>/<b>.
  static bool last_two(std::string_view topic, std::string_view& a, std::string_view& b) {
    const auto slash = topic.rfind('/');
    if (slash == topic.npos || slash == 0) return false;
    b = topic.substr(slash + 1);
    const auto before = topic.rfind('/', slash - 1);
    a = before == topic.npos ? topic.substr(0, slash)
                             : topic.substr(before + 1, slash - before - 1);
    return !a.empty() && !b.empty();
  }

  void espresense(std::string_view topic, const Json& body) {
    std::string_view device, node;
    if (!last_two(topic, device, node)) return reject(Reject::BadTopic);
    if (!body.is_object()) return reject(Reject::MalformedJson);
    RawDetection d;
    if (!value_and_time(body, "rssi", nullptr, d)) return;
    if (!resolve(node, device, true, d)) return;
    out.detections.push_back(std::move(d));
  }

  void ruuvi_one(std::string_view gateway, std::string_view tag, const Json& o,
                 const char* time_key) {
    if (!o.is_object()) return reject(Reject::WrongType);
    RawDetection d;
    if (!value_and_time(o, "rssi", time_key, d)) return;
    if (!resolve(gateway, tag, true, d)) return;
    out.detections.push_back(std::move(d));
  }

  void ruuvi(std::string_view topic, const Json& body) {
    if (!body.is_object()) return reject(Reject::MalformedJson);
    if (const auto data = body.find("data"); data != body.end() && data->is_object()) {
      // The Ruuvi Gateway's HTTP batch.
      const auto gw = data->find("gw_mac");
      const auto tags = data->find("tags");
      if (gw == data->end() || tags == data->end()) return reject(Reject::MissingField);
      if (!gw->is_string() || !tags->is_object()) return reject(Reject::WrongType);
      for (const auto& [mac, o] : tags->items())
        ruuvi_one(gw->get_ref<const std::string&>(), mac, o, "timestamp");
      return;
    }
    std::string_view gateway, tag;
    if (!last_two(topic, gateway, tag)) return reject(Reject::BadTopic);
    ruuvi_one(gateway, tag, body, "ts");
  }

  void minew(std::string_view reader, const Json& body) {
    if (!body.is_array()) return reject(Reject::MalformedJson);
    for (const auto& o : body) {
      if (!o.is_object()) {
        reject(Reject::WrongType);
        continue;
      }
      const auto mac = o.find("mac");
      if (mac == o.end()) {
        reject(Reject::MissingField);
        continue;
      }
      if (!mac->is_string()) {
        reject(Reject::WrongType);
        continue;
      }
      // Minew gateways stamp ISO 8601 strings; only numeric times are taken.
      RawDetection d;
      const bool numeric_time =
          o.contains("timestamp") && Decoder::number(o.at("timestamp")).has_value();
      if (!value_and_time(o, "rssi", numeric_time ? "timestamp" : nullptr, d)) continue;
      if (!resolve(reader, mac->get_ref<const std::string&>(), true, d)) continue;
      out.detections.push_back(std::move(d));
    }
  }

  void landmarc_one(const Json& o) {
    if (!o.is_object()) return reject(Reject::WrongType);
    const auto r = o.find("reader_id");
    const auto t = o.find("tag_id");
    if (r == o.end() || t == o.end()) return reject(Reject::MissingField);
    if (!r->is_string() || !t->is_string()) return reject(Reject::WrongType);
    RawDetection d;
    if (!value_and_time(o, "value", "time_s", d)) return;
    // Tags not in the site are tracking tags, as in a readings file.
    if (!resolve(r->get_ref<const std::string&>(), t->get_ref<const std::string&>(), false, d))
      return;
    out.detections.push_back(std::move(d));
  }

  void landmarc(const Json& body) {
    if (body.is_array()) {
      for (const auto& o : body) landmarc_one(o);
    } else if (body.is_object()) {
      landmarc_one(body);
    } else {
      reject(Reject::MalformedJson);
    }
  }
};

}  // namespace

void decode_payload(PayloadFormat format, std::string_view topic, std::string_view payload,
                    std::string_view default_reader, const Site& site, const IdMap& ids,
                    double receive_s, DecodeResult& out) {
  Decoder dec{site, ids, receive_s, out};
  if (format == PayloadFormat::Landmarc) {
    thread_local std::vector<LandmarcScanner::Item> items;
    if (LandmarcScanner(payload).scan(items)) {
      for (const auto& item : items) {
        RawDetection d;
        d.value = item.value;
        d.time_s = item.time_s.value_or(receive_s);
        if (dec.resolve(item.reader, item.tag, false, d)) out.detections.push_back(std::move(d));
      }
      return;
    }
  }
  // No exceptions for bad input; a depth limit is not needed as the
  // parser's recursion is bounded by the payload size limit of the source.
  Json body = Json::parse(payload.begin(), payload.end(), nullptr, /*allow_exceptions=*/false);
  if (body.is_discarded()) return dec.reject(Reject::MalformedJson);
  switch (format) {
    case PayloadFormat::Espresense:
      return dec.espresense(topic, body);
    case PayloadFormat::Ruuvi:
      return dec.ruuvi(topic, body);
    case PayloadFormat::Minew:
      return dec.minew(default_reader, body);
    case PayloadFormat::Landmarc:
      return dec.landmarc(body);
  }
}

}  // namespace landmarc::gateway
