#include "landmarc/site.hpp"

#include <cerrno>
#include <charconv>
#include <filesystem>
#include <system_error>

#include <google/protobuf/util/json_util.h>

#include <fmt/format.h>
#include <nlohmann/json.hpp>

#include <cmath>
#include <fstream>
#include <future>
#include <sstream>
#include <unordered_set>

#include "landmarc/algorithms/locator_algorithm.hpp"
#include "landmarc/input_limits.hpp"
#include "landmarc/simulator.hpp"
#include "site.pb.h"

namespace landmarc {
namespace {

std::optional<std::uint32_t> find(const auto& lookup, std::string_view id) {
  auto it = lookup.find(id);
  if (it == lookup.end()) return std::nullopt;
  return it->second;
}

// A field's name for messages ("reference_tags[12].position.x"), put
// together only when a message needs it: validating 100,000 tags builds none.
class FieldName {
 public:
  FieldName(const char* name) : text_(name) {}
  FieldName(const std::string& name) : text_(name) {}
  FieldName(std::string_view list, std::size_t index) : text_(list), index_(index) {}
  FieldName(const FieldName& parent, std::string_view member) : parent_(&parent), text_(member) {}
  FieldName(const FieldName& parent, std::string_view member, std::size_t index)
      : parent_(&parent), text_(member), index_(index) {}

  std::string str() const {
    std::string out = parent_ ? parent_->str() + "." : std::string();
    out += text_;
    if (index_) out += fmt::format("[{}]", *index_);
    return out;
  }

 private:
  const FieldName* parent_ = nullptr;
  std::string_view text_;
  std::optional<std::size_t> index_;
};

// Where an id was given: "readers[3].id", or "reference_grid[7]" without a
// member; kept for every id to name the first use of a duplicate.
struct IdField {
  std::string_view list;
  std::size_t index;
  std::string_view member;
  std::string str() const {
    return member.empty() ? fmt::format("{}[{}]", list, index)
                          : fmt::format("{}[{}].{}", list, index, member);
  }
};

class Validator {
 public:
  explicit Validator(std::string_view source) : source_(source) {}

  [[noreturn]] void fail(const FieldName& field, std::string_view message) const {
    throw SiteError(fmt::format("{}: {}: {}", source_, field.str(), message));
  }

  void finite(double v, const FieldName& field) const {
    if (!std::isfinite(v)) fail(field, fmt::format("must be a finite number, got {}", v));
  }

  Vec3 position(const config::Position& p, const FieldName& field) const {
    finite(p.x(), FieldName(field, "x"));
    finite(p.y(), FieldName(field, "y"));
    finite(p.z(), FieldName(field, "z"));
    return {p.x(), p.y(), p.z()};
  }

  void reserve_ids(std::size_t n) { ids_.reserve(n); }

  void id(const std::string& value, const IdField& where) {
    if (value.empty()) fail(where.str(), "id must not be empty");
    if (value.size() > 64) fail(where.str(), "id longer than 64 characters");
    if (value.find_first_of(",;\n\r\"") != std::string::npos)
      fail(where.str(),
           fmt::format("id '{}' contains one of , ; \" or a line break", escape_for_log(value)));
    // A NUL or an escape sequence would end or rewrite the id in C strings,
    // logs and terminals; an id of spaces only is invisible in every table.
    for (unsigned char c : value)
      if (c < 0x20 || c == 0x7f)
        fail(where.str(),
             fmt::format("id '{}' contains a control character", escape_for_log(value)));
    if (value.find_first_not_of(" \t") == std::string::npos)
      fail(where.str(), "id must not be only spaces");
    auto [it, inserted] = ids_.emplace(value, where);
    if (!inserted)
      fail(where.str(),
           fmt::format("duplicate id '{}' (first used at {})", value, it->second.str()));
  }

 private:
  std::string source_;
  std::unordered_map<std::string, IdField> ids_;
};

TagInfo convert_tag(const config::Tag& t, std::string_view list, std::size_t index,
                    bool position_required, Validator& v) {
  const FieldName field(list, index);
  TagInfo tag;
  v.id(t.id(), {list, index, "id"});
  tag.id = t.id();
  if (t.has_position()) {
    tag.position = v.position(t.position(), FieldName(field, "position"));
  } else if (position_required) {
    v.fail(FieldName(field, "position"), fmt::format("reference tag '{}' has no position", t.id()));
  }
  for (int i = 0; i < t.path_size(); ++i)
    tag.path.push_back(
        v.position(t.path(i), FieldName(field, "path", static_cast<std::size_t>(i))));
  v.finite(t.speed_mps(), FieldName(field, "speed_mps"));
  if (t.speed_mps() < 0) v.fail(FieldName(field, "speed_mps"), "must not be negative");
  if (!tag.path.empty() && t.speed_mps() <= 0)
    v.fail(FieldName(field, "speed_mps"), "a tag with a path needs a positive speed");
  tag.speed_mps = t.speed_mps();
  return tag;
}

// Big site files are mostly their tag lists, and protobuf's JSON parser
// takes about 50 ns a byte. A list whose every element is plain ({"id":
// "...", "position": {"x": n, "y": n, "z": n}}, any key order, plain ASCII
// ids, JSON numbers) is read here straight into Tag messages; the file goes
// to protobuf with such lists emptied. Anything else, anywhere (an escape,
// another key, a string for a number, a repeated key), leaves the file to
// protobuf whole, so what a site means and every error stay protobuf's.
class PlainTagLists {
 public:
  // One element as protobuf would have read it: an id (empty if absent) and
  // a position message (axes absent are 0).
  struct Plain {
    std::string_view id;
    bool has_position = false;
    Vec3 position = Vec3::Zero();
  };

  // The lists found plain, or nothing when there is none.
  static std::optional<PlainTagLists> scan(std::string_view json) {
    PlainTagLists out;
    out.text_ = json;
    if (!out.scan_top() || out.lists_.empty()) return std::nullopt;
    return out;
  }

  // The file with each plain list replaced by [].
  std::string reduced() const {
    std::string out;
    out.reserve(text_.size() / 8);
    std::size_t at = 0;
    for (const auto& list : lists_) {
      out.append(text_.substr(at, list.begin - at));
      out += "[]";
      at = list.end;
    }
    out.append(text_.substr(at));
    return out;
  }

  // The plain reference (false) or tracking (true) list, if it was plain.
  const std::vector<Plain>* list(bool tracking) const {
    for (const auto& l : lists_)
      if (l.tracking == tracking) return &l.tags;
    return nullptr;
  }

 private:
  struct List {
    bool tracking;
    std::size_t begin, end;  // the list's brackets, end one past ']'
    std::vector<Plain> tags;
  };

  void ws() {
    while (at_ < text_.size() &&
           (text_[at_] == ' ' || text_[at_] == '\t' || text_[at_] == '\n' || text_[at_] == '\r'))
      ++at_;
  }
  bool eat(char c) {
    ws();
    if (at_ >= text_.size() || text_[at_] != c) return false;
    ++at_;
    return true;
  }
  // A string of printable ASCII without escapes.
  bool plain_string(std::string_view& out) {
    if (!eat('"')) return false;
    const std::size_t begin = at_;
    while (at_ < text_.size() && text_[at_] != '"') {
      const auto c = static_cast<unsigned char>(text_[at_]);
      if (c < 0x20 || c > 0x7e || c == '\\') return false;
      ++at_;
    }
    if (at_ >= text_.size()) return false;
    out = text_.substr(begin, at_ - begin);
    ++at_;
    return true;
  }
  // A JSON number (RFC 8259 grammar) that a double holds.
  bool number(double& out) {
    ws();
    const std::size_t begin = at_;
    auto digits = [&] {
      const std::size_t from = at_;
      while (at_ < text_.size() && text_[at_] >= '0' && text_[at_] <= '9') ++at_;
      return at_ > from;
    };
    if (at_ < text_.size() && text_[at_] == '-') ++at_;
    if (at_ < text_.size() && text_[at_] == '0')
      ++at_;
    else if (!digits())
      return false;
    bool fraction_or_exponent = false;
    if (at_ < text_.size() && text_[at_] == '.') {
      ++at_;
      fraction_or_exponent = true;
      if (!digits()) return false;
    }
    if (at_ < text_.size() && (text_[at_] == 'e' || text_[at_] == 'E')) {
      ++at_;
      fraction_or_exponent = true;
      if (at_ < text_.size() && (text_[at_] == '+' || text_[at_] == '-')) ++at_;
      if (!digits()) return false;
    }
    const auto [end, ec] = std::from_chars(text_.data() + begin, text_.data() + at_, out);
    if (ec != std::errc() || end != text_.data() + at_ || !std::isfinite(out)) return false;
    // Protobuf reads a number without fraction or exponent as an integer
    // first, so "-0" is +0 there (and "-0.0" is -0).
    if (out == 0 && !fraction_or_exponent) out = 0.0;
    return true;
  }
  bool position(Vec3& p) {
    if (!eat('{')) return false;
    bool seen[3] = {false, false, false};
    if (eat('}')) return true;
    do {
      std::string_view key;
      double value = 0;
      if (!plain_string(key) || key.size() != 1 || key[0] < 'x' || key[0] > 'z') return false;
      const int axis = key[0] - 'x';
      if (seen[axis] || !eat(':') || !number(value)) return false;
      seen[axis] = true;
      p[axis] = value;
    } while (eat(','));
    return eat('}');
  }
  bool tag(Plain& t) {
    if (!eat('{')) return false;
    if (eat('}')) return true;
    bool id = false, pos = false;
    do {
      std::string_view key;
      if (!plain_string(key) || !eat(':')) return false;
      if (key == "id" && !id) {
        if (!plain_string(t.id)) return false;
        id = true;
      } else if (key == "position" && !pos) {
        if (!position(t.position)) return false;
        t.has_position = pos = true;
      } else {
        return false;
      }
    } while (eat(','));
    return eat('}');
  }
  bool tag_list(List& list) {
    ws();
    list.begin = at_;
    if (!eat('[')) return false;
    if (!eat(']')) {
      do {
        if (!tag(list.tags.emplace_back())) return false;
      } while (eat(','));
      if (!eat(']')) return false;
    }
    list.end = at_;
    return true;
  }
  // Past any JSON value, without reading it: strings (escapes skipped),
  // brackets counted, anything else up to the next delimiter.
  bool skip_value() {
    ws();
    int depth = 0;
    do {
      if (at_ >= text_.size()) return false;
      const char c = text_[at_];
      if (c == '"') {
        for (++at_; at_ < text_.size() && text_[at_] != '"'; ++at_)
          if (text_[at_] == '\\') ++at_;
        if (at_ >= text_.size()) return false;
        ++at_;
      } else if (c == '{' || c == '[') {
        ++depth;
        ++at_;
      } else if (c == '}' || c == ']') {
        if (--depth < 0) return false;
        ++at_;
      } else if (depth == 0) {
        while (at_ < text_.size() &&
               std::string_view(",}] \t\n\r").find(text_[at_]) == std::string_view::npos)
          ++at_;
      } else {
        ++at_;
      }
    } while (depth > 0);
    return true;
  }
  bool scan_top() {
    if (!eat('{')) return false;
    if (eat('}')) return true;
    bool listed[2] = {false, false};
    do {
      std::string_view key;
      if (!plain_string(key) || !eat(':')) return false;
      const bool reference = key == "reference_tags" || key == "referenceTags";
      const bool tracking = key == "tracking_tags" || key == "trackingTags";
      if (reference || tracking) {
        if (listed[tracking]) return false;  // both spellings: protobuf's to judge
        listed[tracking] = true;
        const std::size_t start = at_;
        List list{tracking, 0, 0, {}};
        if (tag_list(list)) {
          lists_.push_back(std::move(list));
          continue;
        }
        at_ = start;  // not plain: this list stays protobuf's
      }
      if (!skip_value()) return false;
    } while (eat(','));
    if (!eat('}')) return false;
    ws();
    return at_ == text_.size();
  }

  std::string_view text_;
  std::size_t at_ = 0;
  std::vector<List> lists_;
};

// What convert_tag makes of the same element read by protobuf.
TagInfo convert_plain_tag(const PlainTagLists::Plain& t, std::string_view list, std::size_t index,
                          bool position_required, Validator& v) {
  TagInfo tag;
  tag.id = t.id;
  v.id(tag.id, {list, index, "id"});
  if (t.has_position)
    tag.position = t.position;
  else if (position_required)
    v.fail(FieldName(FieldName(list, index), "position"),
           fmt::format("reference tag '{}' has no position", tag.id));
  return tag;
}

void expand_reference_grid(const config::ReferenceGrid& g, Site& site, Validator& v) {
  const std::string f = "reference_grid";
  Vec3 origin = v.position(g.origin(), f + ".origin");
  Vec3 spacing = v.position(g.spacing(), f + ".spacing");
  const std::uint64_t nz = g.count_z() == 0 ? 1 : g.count_z();
  const std::uint64_t total = std::uint64_t{g.count_x()} * g.count_y() * nz;
  if (total > 10'000'000) v.fail(f, "more than 10,000,000 grid tags");
  // Exactly, not by doubling: a service holds the site for its whole life.
  site.reference_tags.reserve(site.reference_tags.size() + total);
  const int width = static_cast<int>(std::to_string(total == 0 ? 0 : total - 1).size());
  std::uint64_t n = 0;
  for (std::uint64_t z = 0; z < nz; ++z)
    for (std::uint32_t y = 0; y < g.count_y(); ++y)
      for (std::uint32_t x = 0; x < g.count_x(); ++x, ++n) {
        TagInfo tag;
        tag.id = fmt::format("{}{:0{}}", g.id_prefix(), n, width);
        v.id(tag.id, {"reference_grid", n, {}});
        tag.position = Vec3(origin.x() + x * spacing.x(), origin.y() + y * spacing.y(),
                            origin.z() + double(z) * spacing.z());
        site.reference_tags.push_back(std::move(tag));
      }
}

void generate_tracking_tags(const config::TrackingGenerator& g, Site& site, Validator& v) {
  const std::string f = "tracking_generator";
  Vec3 lo = v.position(g.min(), f + ".min");
  Vec3 hi = v.position(g.max(), f + ".max");
  if ((hi.array() < lo.array()).any()) v.fail(f + ".max", "must not be below min");
  if (g.count() > 10'000'000) v.fail(f + ".count", "more than 10,000,000 tags");
  // SplitMix64: tiny, seedable, and identical on every platform (std::
  // distributions are not), so a site expands the same way everywhere.
  std::uint64_t state = g.seed();
  auto next_unit = [&state] {
    state += 0x9E3779B97F4A7C15ull;
    std::uint64_t z = state;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    z ^= z >> 31;
    return double(z >> 11) * 0x1.0p-53;
  };
  site.tracking_tags.reserve(site.tracking_tags.size() + g.count());
  const int width = static_cast<int>(std::to_string(g.count() == 0 ? 0 : g.count() - 1).size());
  for (std::uint32_t i = 0; i < g.count(); ++i) {
    TagInfo tag;
    tag.id = fmt::format("{}{:0{}}", g.id_prefix(), i, width);
    v.id(tag.id, {"tracking_generator", i, {}});
    Vec3 p;
    for (int a = 0; a < 3; ++a) p[a] = lo[a] + (hi[a] - lo[a]) * next_unit();
    tag.position = p;
    site.tracking_tags.push_back(std::move(tag));
  }
}

// RFC 8259 leaves duplicate object keys to the reader, and protobuf's JSON
// parser keeps the last (or merges lists): a site file that says two things
// is refused instead. Both spellings of a key (snake_case, lowerCamelCase)
// name the same field, so they are compared in snake_case.
class DuplicateKeyFinder : public nlohmann::json_sax<nlohmann::json> {
 public:
  std::string duplicate;  // path of the first repeated key, empty if none
  std::string syntax_error;

  bool null() override { return value(); }
  bool boolean(bool) override { return value(); }
  bool number_integer(number_integer_t) override { return value(); }
  bool number_unsigned(number_unsigned_t) override { return value(); }
  bool number_float(number_float_t, const string_t&) override { return value(); }
  bool string(string_t&) override { return value(); }
  bool binary(binary_t&) override { return value(); }
  bool start_object(std::size_t) override {
    value();
    frames_.push_back({true, {}, {}, 0});
    return true;
  }
  bool end_object() override {
    frames_.pop_back();
    return true;
  }
  bool start_array(std::size_t) override {
    value();
    frames_.push_back({false, {}, {}, 0});
    return true;
  }
  bool end_array() override {
    frames_.pop_back();
    return true;
  }
  bool key(string_t& k) override {
    auto& f = frames_.back();
    f.key = snake_case(k);
    if (!f.keys.insert(f.key).second) {
      duplicate = path();
      return false;
    }
    return true;
  }
  bool parse_error(std::size_t position, const std::string&,
                   const nlohmann::detail::exception& e) override {
    syntax_error = fmt::format("not valid JSON at byte {}: {}", position, e.what());
    return false;
  }

 private:
  struct Frame {
    bool object;
    std::unordered_set<std::string> keys;
    std::string key;
    std::size_t next_index;
  };
  static std::string snake_case(const std::string& k) {
    std::string out;
    for (char c : k) {
      if (c >= 'A' && c <= 'Z') {
        out += '_';
        out += static_cast<char>(c - 'A' + 'a');
      } else {
        out += c;
      }
    }
    return out;
  }
  bool value() {
    if (!frames_.empty() && !frames_.back().object) ++frames_.back().next_index;
    return true;
  }
  std::string path() const {
    std::string p;
    for (const auto& f : frames_) {
      if (f.object) {
        if (!p.empty()) p += '.';
        p += f.key;
      } else {
        p += fmt::format("[{}]", f.next_index - 1);
      }
    }
    return p;
  }
  std::vector<Frame> frames_;
};

void reject_duplicate_keys(std::string_view json, std::string_view source) {
  DuplicateKeyFinder finder;
  nlohmann::json::sax_parse(json.begin(), json.end(), &finder);
  if (!finder.duplicate.empty())
    throw SiteError(fmt::format("{}: {}: duplicate key (each key may appear once per object)",
                                source, escape_for_log(finder.duplicate, 200)));
  if (!finder.syntax_error.empty())
    throw SiteError(fmt::format("{}: {}", source, finder.syntax_error));
}

void convert_zones(const config::Site& msg, Site& site, const Validator& v) {
  std::unordered_map<std::string, int> seen;
  for (int i = 0; i < msg.zones_size(); ++i) {
    const auto& z = msg.zones(i);
    const std::string f = fmt::format("zones[{}]", i);
    ZoneInfo zone;
    if (z.id().empty()) v.fail(f + ".id", "id must not be empty");
    if (z.id().size() > 64) v.fail(f + ".id", "id longer than 64 characters");
    for (unsigned char c : z.id())
      if (c < 0x20 || c == 0x7f || c == '/')
        v.fail(f + ".id",
               fmt::format("id '{}' contains a control character or '/'", escape_for_log(z.id())));
    if (auto [it, inserted] = seen.emplace(z.id(), i); !inserted)
      v.fail(f + ".id", fmt::format("duplicate zone id '{}' (first used at zones[{}])",
                                    escape_for_log(z.id()), it->second));
    zone.id = z.id();
    zone.name = z.name();
    const bool circle = z.has_center() || z.radius_m() != 0;
    if (circle == (z.polygon_size() > 0))
      v.fail(f, "a zone is either a polygon or a circle (center and radius_m)");
    for (int k = 0; k < z.polygon_size(); ++k)
      zone.polygon.push_back(v.position(z.polygon(k), fmt::format("{}.polygon[{}]", f, k)));
    if (!circle && zone.polygon.size() < 3)
      v.fail(f + ".polygon", fmt::format("needs at least 3 vertices, got {}", zone.polygon.size()));
    if (circle) {
      if (!z.has_center()) v.fail(f + ".center", "a circle needs a center");
      zone.center = v.position(z.center(), f + ".center");
      v.finite(z.radius_m(), f + ".radius_m");
      if (z.radius_m() <= 0) v.fail(f + ".radius_m", "must be positive");
      zone.radius_m = z.radius_m();
    }
    auto non_negative = [&](double value, const char* name) {
      v.finite(value, f + "." + name);
      if (value < 0) v.fail(f + "." + name, "must not be negative");
      return value;
    };
    zone.tolerance_m = non_negative(z.tolerance_m(), "tolerance_m");
    zone.exit_delay_s = non_negative(z.exit_delay_s(), "exit_delay_s");
    zone.min_dwell_s = non_negative(z.min_dwell_s(), "min_dwell_s");
    zone.timeout_s = non_negative(z.timeout_s(), "timeout_s");
    if (z.has_z_min()) {
      v.finite(z.z_min(), f + ".z_min");
      zone.z_min = z.z_min();
    }
    if (z.has_z_max()) {
      v.finite(z.z_max(), f + ".z_max");
      zone.z_max = z.z_max();
    }
    if (zone.z_min && zone.z_max && *zone.z_max < *zone.z_min)
      v.fail(f + ".z_max", "must not be below z_min");
    if (z.has_floor()) zone.floor = z.floor();
    site.zones.push_back(std::move(zone));
  }
}

// Site files from this size on are checked for duplicate keys on a thread
// of their own.
constexpr std::size_t kConcurrentCheckBytes = 256 * 1024;

}  // namespace

std::string_view to_string(SignalKind kind) {
  return kind == SignalKind::PowerLevel ? "POWER_LEVEL" : "RSSI_DBM";
}

std::optional<std::uint32_t> Site::reader_index(std::string_view id) const {
  return find(reader_lookup_, id);
}
std::optional<std::uint32_t> Site::reference_index(std::string_view id) const {
  return find(reference_lookup_, id);
}
std::optional<std::uint32_t> Site::tracking_index(std::string_view id) const {
  return find(tracking_lookup_, id);
}

void Site::index() {
  reader_lookup_.clear();
  reference_lookup_.clear();
  tracking_lookup_.clear();
  reader_lookup_.reserve(readers.size());
  reference_lookup_.reserve(reference_tags.size());
  tracking_lookup_.reserve(tracking_tags.size());
  for (std::uint32_t i = 0; i < readers.size(); ++i) reader_lookup_.emplace(readers[i].id, i);
  for (std::uint32_t i = 0; i < reference_tags.size(); ++i)
    reference_lookup_.emplace(reference_tags[i].id, i);
  for (std::uint32_t i = 0; i < tracking_tags.size(); ++i)
    tracking_lookup_.emplace(tracking_tags[i].id, i);
}

namespace {
config::Site parse_message(std::string_view json, std::string_view source) {
  // The duplicate-key check reads the text on its own, so on a big file it
  // runs beside protobuf's parser; its verdict still comes second.
  std::future<void> duplicates;
  if (json.size() >= kConcurrentCheckBytes) try {
      duplicates =
          std::async(std::launch::async, [json, source] { reject_duplicate_keys(json, source); });
    } catch (const std::system_error&) {
      // No thread to be had: checked below on this one.
    }
  config::Site msg;
  google::protobuf::util::JsonParseOptions options;
  options.ignore_unknown_fields = false;
  auto status = google::protobuf::util::JsonStringToMessage(
      google::protobuf::StringPiece(json.data(), json.size()), &msg, options);
  if (!status.ok()) {
    // Protobuf's parser messages may span lines (with a caret line): keep one.
    std::string text(status.message());
    if (text.empty()) text = status.ToString();
    std::string line;
    for (char c : text) {
      if (c == '\n' || c == '\r') c = ' ';
      if (c == ' ' && (line.empty() || line.back() == ' ')) continue;
      line += c;
    }
    while (!line.empty() && (line.back() == ' ' || line.back() == '^')) line.pop_back();
    throw SiteError(fmt::format("{}: {}", source, line));  // waits for the check, ignores it
  }
  if (duplicates.valid())
    duplicates.get();
  else
    reject_duplicate_keys(json, source);
  return msg;
}
}  // namespace

Site parse_site(std::string_view json, std::string_view source, TagListReading reading) {
  config::Site msg;
  auto plain = reading == TagListReading::Scanned ? PlainTagLists::scan(json) : std::nullopt;
  if (plain) try {
      msg = parse_message(plain->reduced(), source);
    } catch (const SiteError&) {
      plain.reset();
      msg = parse_message(json, source);  // the whole file's own error
    }
  else
    msg = parse_message(json, source);
  const auto* plain_references = plain ? plain->list(false) : nullptr;
  const auto* plain_tracking = plain ? plain->list(true) : nullptr;

  Validator v(source);
  Site site;
  site.name = msg.name();
  site.comment = msg.comment();
  // Proto3 enums are open: a number such as 7 parses, and means nothing.
  if (!config::SignalKind_IsValid(msg.signal()))
    v.fail("signal", fmt::format("unknown signal {} (RSSI_DBM or POWER_LEVEL)",
                                 static_cast<int>(msg.signal())));
  site.signal = msg.signal() == config::POWER_LEVEL ? SignalKind::PowerLevel : SignalKind::RssiDbm;

  if (msg.readers_size() == 0) v.fail("readers", "a site needs at least one reader");
  const std::size_t references = plain_references
                                     ? plain_references->size()
                                     : static_cast<std::size_t>(msg.reference_tags_size());
  const std::size_t tracking =
      plain_tracking ? plain_tracking->size() : static_cast<std::size_t>(msg.tracking_tags_size());
  v.reserve_ids(static_cast<std::size_t>(msg.readers_size()) + references + tracking);
  site.readers.reserve(static_cast<std::size_t>(msg.readers_size()));
  for (int i = 0; i < msg.readers_size(); ++i) {
    const auto& r = msg.readers(i);
    const auto index = static_cast<std::size_t>(i);
    v.id(r.id(), {"readers", index, "id"});
    ReaderInfo reader{r.id(), std::nullopt};
    if (r.has_position())
      reader.position =
          v.position(r.position(), FieldName(FieldName("readers", index), "position"));
    site.readers.push_back(std::move(reader));
  }
  site.reference_tags.reserve(references);
  if (plain_references)
    for (std::size_t i = 0; i < references; ++i)
      site.reference_tags.push_back(
          convert_plain_tag((*plain_references)[i], "reference_tags", i, true, v));
  for (int i = 0; i < msg.reference_tags_size(); ++i)
    site.reference_tags.push_back(
        convert_tag(msg.reference_tags(i), "reference_tags", static_cast<std::size_t>(i), true, v));
  if (msg.has_reference_grid()) expand_reference_grid(msg.reference_grid(), site, v);
  site.tracking_tags.reserve(tracking);
  if (plain_tracking)
    for (std::size_t i = 0; i < tracking; ++i)
      site.tracking_tags.push_back(
          convert_plain_tag((*plain_tracking)[i], "tracking_tags", i, false, v));
  for (int i = 0; i < msg.tracking_tags_size(); ++i)
    site.tracking_tags.push_back(
        convert_tag(msg.tracking_tags(i), "tracking_tags", static_cast<std::size_t>(i), false, v));
  if (msg.has_tracking_generator()) generate_tracking_tags(msg.tracking_generator(), site, v);

  const auto& loc = msg.locator();
  if (loc.has_k()) {
    if (loc.k() < 1) v.fail("locator.k", fmt::format("must be at least 1, got {}", loc.k()));
    if (loc.k() > kMaxK)
      v.fail("locator.k", fmt::format("must be at most {}, got {}", kMaxK, loc.k()));
    site.k = loc.k();
  }
  site.missing_value = site.signal == SignalKind::PowerLevel ? 9.0 : -110.0;
  if (loc.has_missing_value()) {
    v.finite(loc.missing_value(), "locator.missing_value");
    site.missing_value = loc.missing_value();
  }
  if (loc.has_algorithm()) {
    if (!algorithms::find_algorithm(loc.algorithm()))
      v.fail("locator.algorithm", fmt::format("unknown algorithm '{}' (known: {})", loc.algorithm(),
                                              algorithms::algorithm_names()));
    site.algorithm = loc.algorithm();
  }
  convert_zones(msg, site, v);
  site.simulation = msg.simulation();
  try {
    simulation_parameters(site.simulation);  // durations, probabilities, ranges
  } catch (const SiteError& e) {
    throw SiteError(fmt::format("{}: {}", source, e.what()));
  }
  site.index();
  return site;
}

Site load_site(const std::filesystem::path& path) {
  std::error_code ec;
  // A site file missing on the host of a container bind mount arrives as an
  // empty directory: say so rather than "unexpected end of input".
  if (std::filesystem::is_directory(path, ec))
    throw SiteError(
        fmt::format("{}: is a directory, not a site file (a bind mount of a missing "
                    "file makes one)",
                    path.string()));
  std::ifstream in(path, std::ios::binary);
  if (!in)
    throw SiteError(fmt::format("{}: cannot open site file: {}", path.string(),
                                std::generic_category().message(errno)));
  // In one read where the size is known (a regular file), else streamed.
  std::string text;
  const auto size = std::filesystem::file_size(path, ec);
  if (!ec && size > 0) {
    text.resize(static_cast<std::size_t>(size));
    in.read(text.data(), static_cast<std::streamsize>(size));
    text.resize(static_cast<std::size_t>(in.gcount()));
    if (in.gcount() == static_cast<std::streamsize>(size) && in.peek() != EOF) {
      std::ostringstream rest;
      rest << in.rdbuf();  // the file grew meanwhile
      text += rest.str();
    }
  } else {
    std::ostringstream all;
    all << in.rdbuf();
    text = all.str();
  }
  return parse_site(text, path.string());
}

}  // namespace landmarc
