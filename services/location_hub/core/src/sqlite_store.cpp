// The embedded history store: one SQLite file in WAL mode, one transaction
// per batch, prepared statements, incremental vacuum.
//
// Durability: synchronous=NORMAL by default. A batch whose append returned
// is in the write-ahead log through write(2), so it survives a crash or a
// kill -9 of the hub; after a power loss or kernel crash the batches since
// the last checkpoint may be rolled back, never leaving a damaged file.
// "sqlite:PATH?synchronous=full" syncs the log at every commit, so an
// acknowledged batch survives a power loss too (slower). "max_size_mb=N"
// caps the file: past it appends fail as on a full disk, nothing is lost
// that was stored, and retention makes room again. Options join with '&'.

#include <sqlite3.h>

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>
#include <map>
#include <tuple>
#include <unordered_map>

#include "store_common.hpp"

namespace landmarc::hub::detail {
namespace {

constexpr const char* kSchema = R"sql(
-- Locations are clustered on (2-second slot of event time, tag, time) in one
-- B-tree (WITHOUT ROWID): a tag's track seeks once per slot, time ranges
-- (at_instant, retention) are ranges of slots, and the key rejects a repeat
-- of (tag, event_ns). The newest slot's rows wait in recent_batches, one
-- row per stored batch holding its rows packed (fixed-width little-endian
-- numbers: far cheaper than one SQL row per update, and the store keeps them
-- in memory too); when a newer slot begins they move to locations in key
-- order, which appends whole pages there. (Inserted straight into locations,
-- every batch rewrote most of its slot's pages, about a page of log per 2.5
-- updates.) Tag ids and
-- (provider, algorithm) pairs are numbered once in their own tables, so a row
-- is numbers only; received_ns is kept as its offset from event_ns.
-- Every tag once (no index on the name: the store reads the whole table into
-- memory, so numbering a new tag is an append, not a random index write).
CREATE TABLE IF NOT EXISTS tags (
  id   INTEGER PRIMARY KEY,
  name TEXT    NOT NULL
);
CREATE TABLE IF NOT EXISTS sources (
  id          INTEGER PRIMARY KEY,
  provider_id TEXT    NOT NULL,
  algorithm   TEXT    NOT NULL,
  UNIQUE (provider_id, algorithm)
);
CREATE TABLE IF NOT EXISTS locations (
  slot        INTEGER NOT NULL,  -- event_ns / 2000000000
  tag         INTEGER NOT NULL,  -- tags.id
  event_ns    INTEGER NOT NULL,
  received_dt INTEGER NOT NULL,  -- received_ns - event_ns (two's complement)
  x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
  accuracy_m  REAL    NOT NULL,
  source      INTEGER NOT NULL,  -- sources.id
  PRIMARY KEY (slot, tag, event_ns)
) WITHOUT ROWID;
-- rows: 64 bytes per location, tag, event_ns, received_dt (int64), x, y, z,
-- accuracy_m (IEEE double), source (int64), each little-endian.
CREATE TABLE IF NOT EXISTS recent_batches (
  id   INTEGER PRIMARY KEY,
  rows BLOB    NOT NULL
);
CREATE TABLE IF NOT EXISTS fence_events (
  id       INTEGER PRIMARY KEY,
  zone_id  TEXT    NOT NULL,
  tag_id   TEXT    NOT NULL,
  kind     TEXT    NOT NULL CHECK (kind IN ('entry', 'exit')),
  event_ns INTEGER NOT NULL,
  x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS fence_events_zone_time ON fence_events (zone_id, event_ns);
CREATE INDEX IF NOT EXISTS fence_events_time ON fence_events (event_ns);
CREATE TABLE IF NOT EXISTS zones (
  id       TEXT    PRIMARY KEY,
  revision INTEGER NOT NULL,
  body     TEXT    NOT NULL
);
PRAGMA user_version = 3;
)sql";

// The layout above; files of other layouts (1: text-keyed rows, 2: one SQL
// row per waiting update) are refused.
constexpr int kSchemaVersion = 3;
constexpr std::size_t kPackedRowBytes = 64;  // a row of recent_batches.rows

constexpr std::int64_t kSlotNs = 2'000'000'000;  // the index's slot width (schema)

// Rows of one multi-row INSERT: fewer statement steps per update (1,152
// parameters, under SQLite's limit of 32,766).
constexpr std::size_t kRowsPerInsert = 128;
constexpr int kLocationParams = 9;

class Statement {
 public:
  Statement() = default;
  Statement(const Statement&) = delete;
  Statement& operator=(const Statement&) = delete;
  ~Statement() { sqlite3_finalize(stmt_); }
  sqlite3_stmt* get() const { return stmt_; }
  sqlite3_stmt** out() { return &stmt_; }

 private:
  sqlite3_stmt* stmt_ = nullptr;
};

// Resets a statement however the scope is left, so it holds no read lock.
class Use {
 public:
  explicit Use(sqlite3_stmt* s, bool clear = true) : s_(s), clear_(clear) {}
  Use(const Use&) = delete;
  Use& operator=(const Use&) = delete;
  ~Use() {
    sqlite3_reset(s_);
    if (clear_) sqlite3_clear_bindings(s_);
  }

 private:
  sqlite3_stmt* s_;
  bool clear_;
};

std::string column_text(sqlite3_stmt* s, int i) {
  const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(s, i));
  return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(s, i))) : std::string();
}

// A stored row back to a record (tag and source names filled in by the caller):
// columns event_ns, received_dt, x, y, z, accuracy_m.
LocationRecord read_location(sqlite3_stmt* s, int first) {
  LocationRecord r;
  r.event_ns = sqlite3_column_int64(s, first);
  r.received_ns =
      static_cast<std::int64_t>(static_cast<std::uint64_t>(r.event_ns) +
                                static_cast<std::uint64_t>(sqlite3_column_int64(s, first + 1)));
  r.x = sqlite3_column_double(s, first + 2);
  r.y = sqlite3_column_double(s, first + 3);
  r.z = sqlite3_column_double(s, first + 4);
  r.accuracy_m = sqlite3_column_double(s, first + 5);
  return r;
}

std::int64_t slot_of(std::int64_t event_ns) { return event_ns / 2'000'000'000; }

// A location as stored: numbers only (the slot is derived from event_ns).
struct StoredRow {
  std::int64_t slot, tag, event_ns, received_dt;
  double x, y, z, accuracy_m;
  std::int64_t source;
  auto key() const { return std::tie(slot, tag, event_ns); }
};

void put_u64(unsigned char* p, std::uint64_t v) {
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(p, &v, 8);
  } else {
    for (int i = 0; i < 8; ++i) p[i] = static_cast<unsigned char>(v >> (8 * i));
  }
}

std::uint64_t get_u64(const unsigned char* p) {
  std::uint64_t v = 0;
  if constexpr (std::endian::native == std::endian::little) {
    std::memcpy(&v, p, 8);
  } else {
    for (int i = 0; i < 8; ++i) v |= static_cast<std::uint64_t>(p[i]) << (8 * i);
  }
  return v;
}

// Rows packed as recent_batches.rows holds them.
void pack_rows(std::span<const StoredRow> rows, std::vector<unsigned char>& out) {
  out.resize(rows.size() * kPackedRowBytes);
  unsigned char* p = out.data();
  for (const StoredRow& r : rows) {
    put_u64(p, static_cast<std::uint64_t>(r.tag));
    put_u64(p + 8, static_cast<std::uint64_t>(r.event_ns));
    put_u64(p + 16, static_cast<std::uint64_t>(r.received_dt));
    put_u64(p + 24, std::bit_cast<std::uint64_t>(r.x));
    put_u64(p + 32, std::bit_cast<std::uint64_t>(r.y));
    put_u64(p + 40, std::bit_cast<std::uint64_t>(r.z));
    put_u64(p + 48, std::bit_cast<std::uint64_t>(r.accuracy_m));
    put_u64(p + 56, static_cast<std::uint64_t>(r.source));
    p += kPackedRowBytes;
  }
}

StoredRow unpack_row(const unsigned char* p) {
  StoredRow r{};
  r.tag = static_cast<std::int64_t>(get_u64(p));
  r.event_ns = static_cast<std::int64_t>(get_u64(p + 8));
  r.slot = slot_of(r.event_ns);
  r.received_dt = static_cast<std::int64_t>(get_u64(p + 16));
  r.x = std::bit_cast<double>(get_u64(p + 24));
  r.y = std::bit_cast<double>(get_u64(p + 32));
  r.z = std::bit_cast<double>(get_u64(p + 40));
  r.accuracy_m = std::bit_cast<double>(get_u64(p + 48));
  r.source = static_cast<std::int64_t>(get_u64(p + 56));
  return r;
}

// The (tag, event_ns) keys of the waiting rows: open addressing without
// per-key allocation. Keys are only added; when rows leave, the set is
// built again from the rows that stay (few: at most the newest slot's).
class KeySet {
 public:
  // False when the key is already there.
  bool insert(std::int64_t tag, std::int64_t event_ns) {
    if ((size_ + 1) * 2 > slots_.size()) grow();
    return place(tag, event_ns);
  }
  void clear() {
    std::fill(slots_.begin(), slots_.end(), Slot{});
    size_ = 0;
  }

 private:
  struct Slot {
    std::int64_t tag = 0, event_ns = 0;
    bool used = false;
  };
  static std::uint64_t mix(std::int64_t tag, std::int64_t event_ns) {
    std::uint64_t h = static_cast<std::uint64_t>(event_ns) ^
                      (static_cast<std::uint64_t>(tag) * 0x9e3779b97f4a7c15ull);
    h ^= h >> 31;
    h *= 0xbf58476d1ce4e5b9ull;
    h ^= h >> 29;
    return h;
  }
  bool place(std::int64_t tag, std::int64_t event_ns) {
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t i = mix(tag, event_ns) & mask;; i = (i + 1) & mask) {
      Slot& s = slots_[i];
      if (!s.used) {
        s = {tag, event_ns, true};
        ++size_;
        return true;
      }
      if (s.tag == tag && s.event_ns == event_ns) return false;
    }
  }
  void grow() {
    std::vector<Slot> old(std::max<std::size_t>(slots_.size() * 2, 1024));
    old.swap(slots_);
    size_ = 0;
    for (const Slot& s : old)
      if (s.used) place(s.tag, s.event_ns);
  }
  std::vector<Slot> slots_;
  std::size_t size_ = 0;
};

// Tag numbers by name, looked up for every update: open addressing over
// (hash, number, name index), the names in one vector, so a look-up is
// about two cache misses (std::unordered_map: a bucket, a node before, the
// node). Names are only added; the store reads them all again when it must
// forget some.
class NameNumbers {
 public:
  // 0 when the name has no number (numbers start at 1).
  std::int64_t find(const std::string& name) const {
    if (slots_.empty()) return 0;
    const std::uint64_t h = std::hash<std::string>{}(name);
    const std::size_t mask = slots_.size() - 1;
    for (std::size_t i = h & mask;; i = (i + 1) & mask) {
      const Slot& s = slots_[i];
      if (s.name == kEmpty) return 0;
      if (s.hash == h && names_[s.name] == name) return s.id;
    }
  }
  void add(std::string name, std::int64_t id) {
    if ((names_.size() + 1) * 2 > slots_.size()) grow();
    place(std::hash<std::string>{}(name), id, static_cast<std::uint32_t>(names_.size()));
    names_.push_back(std::move(name));
  }
  void clear() {
    slots_.clear();
    names_.clear();
  }

 private:
  static constexpr std::uint32_t kEmpty = UINT32_MAX;
  struct Slot {
    std::uint64_t hash = 0;
    std::int64_t id = 0;
    std::uint32_t name = kEmpty;
  };
  void place(std::uint64_t h, std::int64_t id, std::uint32_t name) {
    const std::size_t mask = slots_.size() - 1;
    std::size_t i = h & mask;
    while (slots_[i].name != kEmpty) i = (i + 1) & mask;
    slots_[i] = {h, id, name};
  }
  void grow() {
    std::vector<Slot> old(std::max<std::size_t>(slots_.size() * 2, 1024));
    old.swap(slots_);
    for (const Slot& s : old)
      if (s.name != kEmpty) place(s.hash, s.id, s.name);
  }
  std::vector<Slot> slots_;
  std::vector<std::string> names_;
};

LocationRecord record_of(const StoredRow& row) {
  LocationRecord r;
  r.event_ns = row.event_ns;
  r.received_ns = static_cast<std::int64_t>(static_cast<std::uint64_t>(row.event_ns) +
                                            static_cast<std::uint64_t>(row.received_dt));
  r.x = row.x;
  r.y = row.y;
  r.z = row.z;
  r.accuracy_m = row.accuracy_m;
  return r;
}

FenceEventRecord read_event(sqlite3_stmt* s) {
  FenceEventRecord e;
  e.zone_id = column_text(s, 0);
  e.tag_id = column_text(s, 1);
  e.kind =
      column_text(s, 2) == "exit" ? FenceEventRecord::Kind::Exit : FenceEventRecord::Kind::Entry;
  e.event_ns = sqlite3_column_int64(s, 3);
  e.x = sqlite3_column_double(s, 4);
  e.y = sqlite3_column_double(s, 5);
  e.z = sqlite3_column_double(s, 6);
  return e;
}

sqlite3_int64 clamp_limit(std::size_t limit) {
  return limit > static_cast<std::size_t>(INT64_MAX) ? INT64_MAX
                                                     : static_cast<sqlite3_int64>(limit);
}

struct SqliteOptions {
  std::string synchronous = "NORMAL";
  std::uint64_t max_size_bytes = 0;  // 0: as large as the disk allows
};

class SqliteStore final : public HistoryStore {
 public:
  SqliteStore(const std::string& path, const SqliteOptions& options) : path_(path) {
    const int rc =
        sqlite3_open_v2(path.c_str(), &db_,
                        SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX, nullptr);
    if (rc != SQLITE_OK) {
      std::string msg = db_ ? sqlite3_errmsg(db_) : sqlite3_errstr(rc);
      sqlite3_close(db_);
      db_ = nullptr;
      throw StoreError("sqlite " + path + ": cannot open: " + msg);
    }
    try {
      if (sqlite3_db_readonly(db_, "main") == 1) {
        throw StoreError("sqlite " + path_ +
                         ": the database file is read-only (check its permissions and the file "
                         "system); the hub needs to write its history");
      }
      sqlite3_extended_result_codes(db_, 1);
      sqlite3_busy_timeout(db_, 5000);
      // auto_vacuum takes effect only before the first table is created.
      exec("PRAGMA auto_vacuum = INCREMENTAL", "set auto_vacuum");
      exec_checked_mode();
      exec("PRAGMA synchronous = " + options.synchronous, "set synchronous");
      if (options.max_size_bytes > 0) {
        // A hard cap: past it, writes fail as on a full disk (SQLITE_FULL).
        const std::int64_t pages =
            static_cast<std::int64_t>(options.max_size_bytes) / query_int("PRAGMA page_size");
        exec("PRAGMA max_page_count = " + std::to_string(std::max<std::int64_t>(pages, 1)),
             "set max_page_count");
      }
      exec("PRAGMA cache_size = -65536", "set cache_size");
      exec("PRAGMA journal_size_limit = 67108864", "set journal_size_limit");
      // A checkpoint every 16 MiB of log rather than SQLite's 4 MiB: pages
      // written again and again (the waiting rows, the tree's last pages)
      // are copied into the file once per checkpoint, and each checkpoint
      // syncs the file. (Commits are in the log either way.)
      exec("PRAGMA wal_autocheckpoint = 4096", "set wal_autocheckpoint");
      check_layout();
      exec(kSchema, "create the schema");
      prepare(insert_location_, insert_sql("INSERT OR IGNORE INTO locations", 1));
      prepare(insert_locations_, insert_sql("INSERT OR IGNORE INTO locations", kRowsPerInsert));
      prepare(insert_recent_batch_, "INSERT INTO recent_batches (rows) VALUES (?1)");
      prepare(recent_batches_, "SELECT rows FROM recent_batches");
      prepare(clear_recent_, "DELETE FROM recent_batches");
      prepare(data_version_, "PRAGMA data_version");
      prepare(insert_tag_, "INSERT INTO tags (name) VALUES (?1)");
      prepare(all_tags_, "SELECT id, name FROM tags");
      prepare(tag_name_, "SELECT name FROM tags WHERE id = ?1");
      prepare(insert_source_, "INSERT INTO sources (provider_id, algorithm) VALUES (?1, ?2)");
      prepare(find_source_, "SELECT id FROM sources WHERE provider_id = ?1 AND algorithm = ?2");
      prepare(source_name_, "SELECT provider_id, algorithm FROM sources WHERE id = ?1");
      prepare(insert_event_,
              "INSERT INTO fence_events (zone_id, tag_id, kind, event_ns, x, y, z) "
              "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
      prepare(track_,
              "SELECT event_ns, received_dt, x, y, z, accuracy_m, source FROM locations "
              "WHERE slot = ?1 AND tag = ?2 AND event_ns BETWEEN ?3 AND ?4 ORDER BY event_ns");
      // Two ordered look-ups: min() and max() together would scan the table.
      prepare(time_span_,
              "SELECT (SELECT slot FROM locations ORDER BY slot LIMIT 1), "
              "(SELECT slot FROM locations ORDER BY slot DESC LIMIT 1)");
      // The bare columns come from the row holding max(event_ns) (SQLite).
      prepare(at_instant_,
              "SELECT max(event_ns), received_dt, x, y, z, accuracy_m, source, tag FROM locations "
              "WHERE slot BETWEEN ?1 / 2000000000 AND ?2 / 2000000000 "
              "AND event_ns BETWEEN ?1 AND ?2 GROUP BY tag");
      prepare(zone_events_,
              "SELECT zone_id, tag_id, kind, event_ns, x, y, z FROM fence_events "
              "WHERE zone_id = ?1 AND event_ns BETWEEN ?2 AND ?3 ORDER BY event_ns, id LIMIT ?4");
      prepare(all_events_,
              "SELECT zone_id, tag_id, kind, event_ns, x, y, z FROM fence_events "
              "WHERE event_ns BETWEEN ?1 AND ?2 ORDER BY event_ns, id LIMIT ?3");
      prepare(put_zone_, "INSERT OR REPLACE INTO zones (id, revision, body) VALUES (?1, ?2, ?3)");
      prepare(delete_zone_, "DELETE FROM zones WHERE id = ?1");
      prepare(zones_, "SELECT body FROM zones ORDER BY id");
      prepare(begin_, "BEGIN IMMEDIATE");
      prepare(begin_read_, "BEGIN");
      prepare(commit_, "COMMIT");
    } catch (...) {
      close();
      throw;
    }
  }

  ~SqliteStore() override { close(); }

  std::size_t append_locations(std::span<const LocationRecord> batch) override {
    std::size_t stored = 0;
    transaction("append_locations", [&] {
      stored = 0;
      load_recent();
      recent_valid_ = false;  // until this transaction commits
      // Late rows (of a slot already settled) go straight to locations; the
      // others wait in recent_batches unless already there. Of a repeated
      // key the first in the batch is kept.
      std::vector<StoredRow> late, fresh;
      fresh.reserve(batch.size());
      for (const LocationRecord& r : batch) {
        if (r.tag_id.empty() || !std::isfinite(r.x) || !std::isfinite(r.y) || !std::isfinite(r.z)) {
          continue;
        }
        const StoredRow row{slot_of(r.event_ns),
                            tag_id_for(r.tag_id),
                            r.event_ns,
                            static_cast<std::int64_t>(static_cast<std::uint64_t>(r.received_ns) -
                                                      static_cast<std::uint64_t>(r.event_ns)),
                            r.x,
                            r.y,
                            r.z,
                            stored_accuracy(r.accuracy_m),
                            source_id_for(r.provider_id, r.algorithm)};
        if (row.slot <= settled_slot_) {
          late.push_back(row);
        } else if (recent_keys_.insert(row.tag, row.event_ns)) {
          fresh.push_back(row);
        }
      }
      // In key order the late rows sweep their slots' pages once.
      std::stable_sort(late.begin(), late.end(),
                       [](const StoredRow& a, const StoredRow& b) { return a.key() < b.key(); });
      stored += insert_settled(late);
      if (!fresh.empty()) {
        write_recent_batch(fresh);
        stored += fresh.size();
        for (const StoredRow& row : fresh) {
          recent_newest_slot_ = std::max(recent_newest_slot_, row.slot);
          recent_oldest_slot_ = std::min(recent_oldest_slot_, row.slot);
        }
        recent_rows_.insert(recent_rows_.end(), fresh.begin(), fresh.end());
      }
      if (recent_oldest_slot_ < recent_newest_slot_) settle_before(recent_newest_slot_);
    });
    recent_valid_ = true;
    return stored;
  }

  void append_events(std::span<const FenceEventRecord> batch) override {
    if (batch.empty()) return;
    transaction("append_events", [&] {
      sqlite3_stmt* s = insert_event_.get();
      for (const FenceEventRecord& e : batch) {
        Use use(s);
        bind_text(s, 1, e.zone_id);
        bind_text(s, 2, e.tag_id);
        bind_text(s, 3, e.kind == FenceEventRecord::Kind::Exit ? "exit" : "entry");
        sqlite3_bind_int64(s, 4, e.event_ns);
        sqlite3_bind_double(s, 5, e.x);
        sqlite3_bind_double(s, 6, e.y);
        sqlite3_bind_double(s, 7, e.z);
        step_done(s, "append_events");
      }
    });
  }

  std::vector<LocationRecord> track(const std::string& tag_id, std::int64_t from_ns,
                                    std::int64_t to_ns, std::size_t limit) override {
    std::vector<LocationRecord> out;
    read_transaction("track", [&] {
      out.clear();
      const std::int64_t tag = find_tag(tag_id);
      if (tag == 0) return;
      settled_track(out, tag, tag_id, from_ns, to_ns, limit);
      // The newest rows (all later than those above).
      if (out.size() >= limit) return;
      std::vector<const StoredRow*> hits;
      for (const StoredRow& row : recent_rows_) {
        if (row.tag == tag && row.event_ns >= from_ns && row.event_ns <= to_ns)
          hits.push_back(&row);
      }
      std::sort(hits.begin(), hits.end(),
                [](const StoredRow* a, const StoredRow* b) { return a->event_ns < b->event_ns; });
      for (const StoredRow* row : hits) {
        if (out.size() >= limit) break;
        out.push_back(record_of(*row));
        name_record(out.back(), tag_id, row->source);
      }
    });
    return out;
  }

  std::vector<LocationRecord> at_instant(std::int64_t at_ns, std::int64_t max_age_ns) override {
    std::vector<LocationRecord> out;
    read_transaction("at_instant", [&] {
      out.clear();
      std::unordered_map<std::int64_t, std::size_t> row_of_tag;
      std::vector<std::int64_t> sources;
      const std::int64_t from_ns = instant_from(at_ns, max_age_ns);
      {
        sqlite3_stmt* s = at_instant_.get();
        Use use(s);
        sqlite3_bind_int64(s, 1, from_ns);
        sqlite3_bind_int64(s, 2, at_ns);
        while (step_row(s, "at_instant")) {
          row_of_tag.emplace(sqlite3_column_int64(s, 7), out.size());
          out.push_back(read_location(s, 0));
          sources.push_back(sqlite3_column_int64(s, 6));
        }
      }
      // A tag's waiting row is newer than its settled one and replaces it.
      for (const StoredRow& row : recent_rows_) {
        if (row.event_ns < from_ns || row.event_ns > at_ns) continue;
        const auto [it, fresh] = row_of_tag.emplace(row.tag, out.size());
        if (fresh) {
          out.push_back(record_of(row));
          sources.push_back(row.source);
        } else if (row.event_ns > out[it->second].event_ns) {
          out[it->second] = record_of(row);
          sources[it->second] = row.source;
        }
      }
      for (const auto& [tag, i] : row_of_tag) name_record(out[i], tag_name(tag), sources[i]);
    });
    // By tag id, byte by byte (as PostgreSQL's COLLATE "C").
    std::sort(out.begin(), out.end(),
              [](const LocationRecord& a, const LocationRecord& b) { return a.tag_id < b.tag_id; });
    return out;
  }

  std::vector<FenceEventRecord> events(const std::string& zone_id, std::int64_t from_ns,
                                       std::int64_t to_ns, std::size_t limit) override {
    std::vector<FenceEventRecord> out;
    sqlite3_stmt* s = zone_id.empty() ? all_events_.get() : zone_events_.get();
    Use use(s);
    int i = 1;
    if (!zone_id.empty()) bind_text(s, i++, zone_id);
    sqlite3_bind_int64(s, i++, from_ns);
    sqlite3_bind_int64(s, i++, to_ns);
    sqlite3_bind_int64(s, i, clamp_limit(limit));
    while (step_row(s, "events")) out.push_back(read_event(s));
    return out;
  }

  void put_zone(const Zone& zone) override {
    transaction("put_zone", [&] {
      sqlite3_stmt* s = put_zone_.get();
      Use use(s);
      bind_text(s, 1, zone.id);
      sqlite3_bind_int64(s, 2, zone.revision);
      const std::string body = zone_to_json(zone);
      bind_text(s, 3, body);
      step_done(s, "put_zone");
    });
  }

  bool delete_zone(const std::string& id) override {
    bool removed = false;
    transaction("delete_zone", [&] {
      sqlite3_stmt* s = delete_zone_.get();
      Use use(s);
      bind_text(s, 1, id);
      step_done(s, "delete_zone");
      removed = sqlite3_changes(db_) > 0;
    });
    return removed;
  }

  std::vector<Zone> zones() override {
    std::vector<Zone> out;
    sqlite3_stmt* s = zones_.get();
    Use use(s);
    while (step_row(s, "zones")) out.push_back(zone_from_json(column_text(s, 0)));
    return out;
  }

  std::uint64_t apply_retention(const Retention& rule, std::int64_t now_ns) override {
    std::uint64_t removed = 0;
    if (const std::int64_t cutoff = retention_cutoff(rule, now_ns); cutoff != INT64_MIN) {
      transaction("apply_retention", [&] {
        removed +=
            exec_count("DELETE FROM locations WHERE slot <= " + std::to_string(slot_of(cutoff)) +
                       " AND event_ns < " + std::to_string(cutoff));
        removed += drop_recent_if([&](const StoredRow& row) { return row.event_ns < cutoff; });
        removed +=
            exec_count("DELETE FROM fence_events WHERE event_ns < " + std::to_string(cutoff));
      });
    }
    if (rule.max_bytes > 0) {
      // Oldest first, in rounds of whole slots: deleting frees whole pages of
      // the slot-ordered table, the estimate is refined each round.
      for (int round = 0; round < 16; ++round) {
        const std::uint64_t used = used_bytes();
        if (used <= rule.max_bytes) break;
        const auto rows = static_cast<std::uint64_t>(query_int("SELECT count(*) FROM locations"));
        std::uint64_t recent = 0;
        read_transaction("apply_retention", [&] { recent = recent_rows_.size(); });
        if (rows + recent == 0) break;
        const double per_row = static_cast<double>(used) / static_cast<double>(rows + recent);
        auto n = static_cast<std::uint64_t>(
                     std::ceil(static_cast<double>(used - rule.max_bytes) / per_row * 1.05)) +
                 1;
        n = std::min(n, rows + recent);
        transaction("apply_retention", [&] {
          // The slots before the one holding the (n+1)-th oldest row (at
          // least the oldest slot, so every round makes progress).
          const std::string slot_of_nth =
              "(SELECT slot FROM locations ORDER BY slot LIMIT 1 OFFSET " + std::to_string(n) + ")";
          const std::string oldest_slot = "(SELECT slot FROM locations ORDER BY slot LIMIT 1)";
          // The newest slot's rows (recent_batches) go only after all others.
          if (n > rows) removed += drop_recent_if([](const StoredRow&) { return true; });
          load_recent();
          const std::string recent_oldest =
              recent_rows_.empty() ? "NULL" : std::to_string(recent_oldest_slot_);
          removed += exec_count(n >= rows ? std::string("DELETE FROM locations")
                                          : "DELETE FROM locations WHERE slot < max(" +
                                                slot_of_nth + ", " + oldest_slot + " + 1)");
          removed += exec_count("DELETE FROM fence_events WHERE event_ns < coalesce(coalesce(" +
                                oldest_slot + ", " + recent_oldest +
                                ") * 2000000000, 9223372036854775807)");
        });
        exec("PRAGMA incremental_vacuum", "incremental vacuum");
      }
    }
    recent_valid_ = false;
    exec("PRAGMA incremental_vacuum", "incremental vacuum");
    exec("PRAGMA wal_checkpoint(TRUNCATE)", "checkpoint");
    return removed;
  }

  std::uint64_t size_bytes() override { return used_bytes(); }
  std::string kind() const override { return "sqlite"; }

 private:
  [[noreturn]] void fail(const std::string& what) const {
    throw StoreError("sqlite " + path_ + ": " + what + ": " + sqlite3_errmsg(db_) +
                     hint(sqlite3_extended_errcode(db_)));
  }

  static std::string hint(int code) {
    switch (code & 0xff) {
      case SQLITE_FULL:
        return " (no space left for the history; free disk space or lower the retention)";
      case SQLITE_READONLY:
        return " (the database or its folder is read-only)";
      case SQLITE_IOERR:
        return " (input/output error on the database file)";
      case SQLITE_CORRUPT:
        return " (the database file is damaged)";
      case SQLITE_BUSY:
        return " (another process holds the database lock)";
      default:
        return "";
    }
  }

  void close() {
    if (!db_) return;
    for (Statement* s : {&insert_recent_batch_,
                         &recent_batches_,
                         &clear_recent_,
                         &data_version_,
                         &begin_read_,
                         &insert_location_,
                         &insert_locations_,
                         &insert_tag_,
                         &all_tags_,
                         &tag_name_,
                         &insert_source_,
                         &find_source_,
                         &source_name_,
                         &insert_event_,
                         &track_,
                         &time_span_,
                         &at_instant_,
                         &zone_events_,
                         &all_events_,
                         &put_zone_,
                         &delete_zone_,
                         &zones_,
                         &begin_,
                         &commit_}) {
      sqlite3_finalize(s->get());
      *s->out() = nullptr;
    }
    sqlite3_close(db_);
    db_ = nullptr;
  }

  void exec(const std::string& sql, const char* what) {
    char* err = nullptr;
    if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
      sqlite3_free(err);
      fail(what);
    }
  }

  void exec_checked_mode() {
    Statement s;
    prepare(s, "PRAGMA journal_mode = WAL");
    if (!step_row(s.get(), "set journal_mode") || column_text(s.get(), 0) != "wal") {
      throw StoreError("sqlite " + path_ + ": cannot switch to write-ahead logging (journal_mode " +
                       column_text(s.get(), 0) + ")");
    }
  }

  std::uint64_t exec_count(const std::string& sql) {
    exec(sql, "apply_retention");
    return static_cast<std::uint64_t>(sqlite3_changes64(db_));
  }

  std::int64_t query_int(const char* sql) {
    Statement s;
    prepare(s, sql);
    if (!step_row(s.get(), sql)) return 0;
    return sqlite3_column_int64(s.get(), 0);
  }

  std::uint64_t used_bytes() {
    const std::int64_t pages = query_int("PRAGMA page_count");
    const std::int64_t free_pages = query_int("PRAGMA freelist_count");
    return static_cast<std::uint64_t>((pages - free_pages) * query_int("PRAGMA page_size"));
  }

  void prepare(Statement& s, const std::string& sql) {
    if (sqlite3_prepare_v3(db_, sql.c_str(), -1, SQLITE_PREPARE_PERSISTENT, s.out(), nullptr) !=
        SQLITE_OK) {
      fail("prepare '" + sql.substr(0, 40) + "'");
    }
  }

  static void bind_text(sqlite3_stmt* s, int i, const std::string& v) {
    sqlite3_bind_text(s, i, v.data(), static_cast<int>(v.size()), SQLITE_STATIC);
  }
  static void bind_text(sqlite3_stmt* s, int i, const char* v) {
    sqlite3_bind_text(s, i, v, -1, SQLITE_STATIC);
  }

  void step_done(sqlite3_stmt* s, const char* what) {
    if (sqlite3_step(s) != SQLITE_DONE) fail(what);
  }
  bool step_row(sqlite3_stmt* s, const char* what) {
    const int rc = sqlite3_step(s);
    if (rc == SQLITE_ROW) return true;
    if (rc == SQLITE_DONE) return false;
    fail(what);
  }

  // Runs body inside BEGIN IMMEDIATE ... COMMIT; any failure rolls back.
  template <typename Body>
  void transaction(const char* what, Body&& body) {
    {
      Use use(begin_.get());
      step_done(begin_.get(), what);
    }
    new_tags_ = false;
    new_sources_.clear();
    try {
      body();
      Use use(commit_.get());
      step_done(commit_.get(), what);
    } catch (...) {
      if (sqlite3_get_autocommit(db_) == 0)
        sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
      forget_new_names();
      throw;
    }
  }

  static std::string insert_sql(const char* verb, std::size_t rows) {
    std::string sql = std::string(verb) +
                      " (slot, tag, event_ns, received_dt, x, y, z, accuracy_m, source) VALUES ";
    for (std::size_t i = 0; i < rows; ++i)
      sql += i ? ",(?,?,?,?,?,?,?,?,?)" : "(?,?,?,?,?,?,?,?,?)";
    return sql;
  }

  // A tag's settled rows in [from_ns, to_ns]: one seek per slot of the
  // settled span, each answering in time order (no sort).
  void settled_track(std::vector<LocationRecord>& out, std::int64_t tag, const std::string& tag_id,
                     std::int64_t from_ns, std::int64_t to_ns, std::size_t limit) {
    {
      sqlite3_stmt* span = time_span_.get();
      Use use(span);
      if (!step_row(span, "track") || sqlite3_column_type(span, 0) == SQLITE_NULL) return;
      // Slots truncate toward zero, so slot 0 spans (-2 s, 2 s).
      const std::int64_t lo = sqlite3_column_int64(span, 0), hi = sqlite3_column_int64(span, 1);
      if (lo > 0) from_ns = std::max<std::int64_t>(from_ns, lo * kSlotNs);
      if (hi < 0) to_ns = std::min<std::int64_t>(to_ns, hi * kSlotNs);
      if (hi >= 0 && hi < INT64_MAX / kSlotNs - 1)
        to_ns = std::min<std::int64_t>(to_ns, (hi + 1) * kSlotNs - 1);
    }
    sqlite3_stmt* s = track_.get();
    for (std::int64_t slot = slot_of(from_ns), last = slot_of(to_ns);
         slot <= last && out.size() < limit; ++slot) {
      Use use(s);
      sqlite3_bind_int64(s, 1, slot);
      sqlite3_bind_int64(s, 2, tag);
      sqlite3_bind_int64(s, 3, from_ns);
      sqlite3_bind_int64(s, 4, to_ns);
      while (out.size() < limit && step_row(s, "track")) {
        out.push_back(read_location(s, 0));
        name_record(out.back(), tag_id, sqlite3_column_int64(s, 6));
      }
    }
  }

  // Inside a transaction: what this connection knows of recent_batches
  // (its rows, their keys and slot span) and the newest settled slot, read
  // again when another connection has written the file or a write of ours
  // rolled back.
  void load_recent() {
    refresh_names();
    if (recent_valid_) return;
    recent_rows_.clear();
    recent_keys_.clear();
    recent_newest_slot_ = INT64_MIN;
    recent_oldest_slot_ = INT64_MAX;
    {
      sqlite3_stmt* s = recent_batches_.get();
      Use use(s);
      while (step_row(s, "read recent_batches")) {
        const auto* p = static_cast<const unsigned char*>(sqlite3_column_blob(s, 0));
        const auto bytes = static_cast<std::size_t>(sqlite3_column_bytes(s, 0));
        if (bytes % kPackedRowBytes != 0) {
          throw StoreError("sqlite " + path_ + ": a row of recent_batches holds " +
                           std::to_string(bytes) + " bytes, not a multiple of " +
                           std::to_string(kPackedRowBytes) + " (damaged file)");
        }
        for (std::size_t at = 0; at < bytes; at += kPackedRowBytes) {
          const StoredRow row = unpack_row(p + at);
          if (!recent_keys_.insert(row.tag, row.event_ns)) continue;
          recent_rows_.push_back(row);
          recent_newest_slot_ = std::max(recent_newest_slot_, row.slot);
          recent_oldest_slot_ = std::min(recent_oldest_slot_, row.slot);
        }
      }
    }
    sqlite3_stmt* span = time_span_.get();
    Use use(span);
    settled_slot_ = step_row(span, "read locations") && sqlite3_column_type(span, 1) != SQLITE_NULL
                        ? sqlite3_column_int64(span, 1)
                        : INT64_MIN;
    recent_valid_ = true;
  }

  // Inside a write transaction: rows as one new row of recent_batches.
  void write_recent_batch(std::span<const StoredRow> rows) {
    pack_rows(rows, packed_);
    sqlite3_stmt* s = insert_recent_batch_.get();
    Use use(s);
    sqlite3_bind_blob(s, 1, packed_.data(), static_cast<int>(packed_.size()), SQLITE_STATIC);
    step_done(s, "append_locations");
  }

  // Inside a write transaction: rows (in key order) into locations, with
  // prepared 64-row statements; returns the rows new there.
  std::size_t insert_settled(std::span<const StoredRow> rows) {
    auto bind_row = [](sqlite3_stmt* s, int first, const StoredRow& row) {
      sqlite3_bind_int64(s, first, row.slot);
      sqlite3_bind_int64(s, first + 1, row.tag);
      sqlite3_bind_int64(s, first + 2, row.event_ns);
      sqlite3_bind_int64(s, first + 3, row.received_dt);
      sqlite3_bind_double(s, first + 4, row.x);
      sqlite3_bind_double(s, first + 5, row.y);
      sqlite3_bind_double(s, first + 6, row.z);
      sqlite3_bind_double(s, first + 7, row.accuracy_m);
      sqlite3_bind_int64(s, first + 8, row.source);
    };
    std::size_t stored = 0, next = 0;
    sqlite3_stmt* many = insert_locations_.get();
    for (; rows.size() - next >= kRowsPerInsert;) {
      Use use(many, /*clear=*/false);  // every parameter is bound again
      for (std::size_t k = 0; k < kRowsPerInsert; ++k)
        bind_row(many, 1 + static_cast<int>(k) * kLocationParams, rows[next++]);
      step_done(many, "append_locations");
      stored += static_cast<std::size_t>(sqlite3_changes(db_));
    }
    sqlite3_stmt* one = insert_location_.get();
    for (; next < rows.size();) {
      Use use(one, /*clear=*/false);
      bind_row(one, 1, rows[next++]);
      step_done(one, "append_locations");
      stored += static_cast<std::size_t>(sqlite3_changes(db_));
    }
    return stored;
  }

  // Inside a write transaction: drops the waiting rows `drop` picks and
  // writes the rest back as one row; returns the rows dropped.
  template <typename Pick>
  std::uint64_t drop_recent_if(Pick drop) {
    load_recent();
    recent_valid_ = false;  // until the transaction commits
    const auto kept = std::stable_partition(recent_rows_.begin(), recent_rows_.end(),
                                            [&](const StoredRow& row) { return !drop(row); });
    const auto dropped = static_cast<std::uint64_t>(recent_rows_.end() - kept);
    if (dropped == 0) return 0;
    recent_rows_.erase(kept, recent_rows_.end());
    rewrite_recent();
    return dropped;
  }

  // Inside a write transaction: recent_batches as one row of recent_rows_.
  void rewrite_recent() {
    {
      Use use(clear_recent_.get());
      step_done(clear_recent_.get(), "append_locations (settling a slot)");
    }
    recent_newest_slot_ = INT64_MIN;
    recent_oldest_slot_ = INT64_MAX;
    recent_keys_.clear();
    for (const StoredRow& row : recent_rows_) {
      recent_keys_.insert(row.tag, row.event_ns);
      recent_newest_slot_ = std::max(recent_newest_slot_, row.slot);
      recent_oldest_slot_ = std::min(recent_oldest_slot_, row.slot);
    }
    if (!recent_rows_.empty()) write_recent_batch(recent_rows_);
  }

  // Moves the waiting rows of slots before `slot` to locations, in key order.
  void settle_before(std::int64_t slot) {
    // (The order of the waiting rows does not matter: readers sort.)
    const auto moving = std::partition(recent_rows_.begin(), recent_rows_.end(),
                                       [&](const StoredRow& row) { return row.slot >= slot; });
    std::sort(moving, recent_rows_.end(),
              [](const StoredRow& a, const StoredRow& b) { return a.key() < b.key(); });
    insert_settled(std::span<const StoredRow>(moving, recent_rows_.end()));
    recent_rows_.erase(moving, recent_rows_.end());
    settled_slot_ = std::max(settled_slot_, slot - 1);
    rewrite_recent();
  }

  // Inside a transaction: after another connection wrote the file, the
  // numbered names are read again, and recent_batches at the next use.
  void refresh_names() {
    std::int64_t version = 0;
    {
      Use use(data_version_.get());
      if (step_row(data_version_.get(), "data_version"))
        version = sqlite3_column_int64(data_version_.get(), 0);
    }
    if (names_valid_ && version == data_version_seen_) return;
    data_version_seen_ = version;
    recent_valid_ = false;
    tag_ids_.clear();
    tag_names_.clear();
    sqlite3_stmt* s = all_tags_.get();
    Use use(s);
    while (step_row(s, "read tags")) {
      std::string name = column_text(s, 1);
      tag_names_.emplace(sqlite3_column_int64(s, 0), name);
      tag_ids_.add(std::move(name), sqlite3_column_int64(s, 0));
    }
    names_valid_ = true;
  }

  // Reads of one consistent snapshot (rows move between the two tables).
  template <typename Body>
  void read_transaction(const char* what, Body&& body) {
    if (sqlite3_get_autocommit(db_) == 0) return body();
    {
      Use use(begin_read_.get());
      step_done(begin_read_.get(), what);
    }
    try {
      load_recent();
      body();
      Use use(commit_.get());
      step_done(commit_.get(), what);
    } catch (...) {
      if (sqlite3_get_autocommit(db_) == 0)
        sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
      throw;
    }
  }

  // A file written in another layout (1: text tag ids in every row; 2: the
  // waiting rows one SQL row each) is not read as this one.
  void check_layout() {
    const std::int64_t version = query_int("PRAGMA user_version");
    const std::int64_t tables =
        query_int("SELECT count(*) FROM sqlite_schema WHERE name = 'locations'");
    if (tables > 0 && version != kSchemaVersion) {
      throw StoreError("sqlite " + path_ + ": the history was written in layout " +
                       std::to_string(version) +
                       (version < kSchemaVersion ? " by an older hub" : " by a newer hub") +
                       "; this hub reads layout " + std::to_string(kSchemaVersion) +
                       " (move the file aside to start a new history)");
    }
  }

  // Looks a name up in the file; 0 when it is not there (ids start at 1).
  std::int64_t lookup_id(sqlite3_stmt* s, const std::string& a, const std::string* b) {
    Use use(s);
    bind_text(s, 1, a);
    if (b) bind_text(s, 2, *b);
    return step_row(s, "look up a name") ? sqlite3_column_int64(s, 0) : 0;
  }

  // Inside a write transaction: the tag's number, numbering it if new.
  std::int64_t tag_id_for(const std::string& name) {
    if (const std::int64_t known = tag_ids_.find(name); known != 0) return known;
    {
      Use use(insert_tag_.get());
      bind_text(insert_tag_.get(), 1, name);
      step_done(insert_tag_.get(), "number a new tag");
    }
    const std::int64_t id = sqlite3_last_insert_rowid(db_);
    new_tags_ = true;
    tag_ids_.add(name, id);
    tag_names_.emplace(id, name);
    return id;
  }

  std::int64_t source_id_for(const std::string& provider, const std::string& algorithm) {
    if (last_source_ && last_source_->first.first == provider &&
        last_source_->first.second == algorithm) {
      return last_source_->second;
    }
    auto key = std::make_pair(provider, algorithm);
    auto it = source_ids_.find(key);
    if (it == source_ids_.end()) {
      std::int64_t id = lookup_id(find_source_.get(), provider, &algorithm);
      if (id == 0) {
        sqlite3_stmt* s = insert_source_.get();
        Use use(s);
        bind_text(s, 1, provider);
        bind_text(s, 2, algorithm);
        step_done(s, "number a new source");
        id = sqlite3_last_insert_rowid(db_);
        new_sources_.push_back(key);
      }
      source_names_.emplace(id, key);
      it = source_ids_.emplace(std::move(key), id).first;
    }
    last_source_ = &*it;
    return it->second;
  }

  // Reading: a tag's number, 0 if it was never stored.
  std::int64_t find_tag(const std::string& name) { return tag_ids_.find(name); }

  const std::string& tag_name(std::int64_t id) {
    auto it = tag_names_.find(id);
    if (it == tag_names_.end()) {
      sqlite3_stmt* s = tag_name_.get();
      Use use(s);
      sqlite3_bind_int64(s, 1, id);
      if (!step_row(s, "tag name"))
        throw StoreError("sqlite " + path_ + ": a row names tag " + std::to_string(id) +
                         ", which the tags table lacks (damaged file)");
      it = tag_names_.emplace(id, column_text(s, 0)).first;
    }
    return it->second;
  }

  void name_record(LocationRecord& r, const std::string& tag, std::int64_t source) {
    r.tag_id = tag;
    auto it = source_names_.find(source);
    if (it == source_names_.end()) {
      sqlite3_stmt* s = source_name_.get();
      Use use(s);
      sqlite3_bind_int64(s, 1, source);
      if (!step_row(s, "source name"))
        throw StoreError("sqlite " + path_ + ": a row names source " + std::to_string(source) +
                         ", which the sources table lacks (damaged file)");
      it =
          source_names_.emplace(source, std::make_pair(column_text(s, 0), column_text(s, 1))).first;
    }
    r.provider_id = it->second.first;
    r.algorithm = it->second.second;
  }

  // After a rollback, the numbers given in it are forgotten.
  void forget_new_names() {
    if (new_tags_) names_valid_ = false;  // all read again from the file
    for (const auto& key : new_sources_) {
      if (auto it = source_ids_.find(key); it != source_ids_.end()) {
        source_names_.erase(it->second);
        source_ids_.erase(it);
      }
    }
    last_source_ = nullptr;
  }

  std::string path_;
  sqlite3* db_ = nullptr;
  // The rows in recent_batches, their keys and slot span, and the newest
  // slot in locations (rows of a slot up to it are late and go there
  // directly).
  std::vector<StoredRow> recent_rows_;
  KeySet recent_keys_;
  std::vector<unsigned char> packed_;  // a batch being written, packed
  std::int64_t recent_newest_slot_ = INT64_MIN, recent_oldest_slot_ = INT64_MAX;
  std::int64_t settled_slot_ = INT64_MIN;
  std::int64_t data_version_seen_ = 0;
  bool recent_valid_ = false, names_valid_ = false;
  Statement insert_recent_batch_, recent_batches_, clear_recent_, data_version_, begin_read_;
  Statement insert_location_, insert_locations_, insert_tag_, all_tags_, tag_name_, insert_source_,
      find_source_, source_name_, insert_event_, track_, time_span_, at_instant_, zone_events_,
      all_events_, put_zone_, delete_zone_, zones_, begin_, commit_;
  // Numbers of tags and sources already in the file (they are never
  // renumbered, so a cached number stays right; a miss asks the file).
  NameNumbers tag_ids_;
  std::unordered_map<std::int64_t, std::string> tag_names_;
  std::map<std::pair<std::string, std::string>, std::int64_t> source_ids_;
  std::unordered_map<std::int64_t, std::pair<std::string, std::string>> source_names_;
  const std::pair<const std::pair<std::string, std::string>, std::int64_t>* last_source_ = nullptr;
  // Numbers given in the open transaction, forgotten if it rolls back.
  bool new_tags_ = false;
  std::vector<std::pair<std::string, std::string>> new_sources_;
};

}  // namespace

std::unique_ptr<HistoryStore> open_sqlite_store(const std::string& spec) {
  const auto q = spec.find('?');
  const std::string path = spec.substr(0, q);
  SqliteOptions options;
  std::string rest = q == std::string::npos ? "" : spec.substr(q + 1);
  while (!rest.empty()) {
    const auto amp = rest.find('&');
    const std::string option = rest.substr(0, amp);
    rest = amp == std::string::npos ? "" : rest.substr(amp + 1);
    if (option == "synchronous=full") {
      options.synchronous = "FULL";
    } else if (option == "synchronous=normal") {
      options.synchronous = "NORMAL";
    } else if (option.rfind("max_size_mb=", 0) == 0) {
      const std::string v = option.substr(12);
      std::uint64_t mb = 0;
      const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), mb);
      if (ec != std::errc() || end != v.data() + v.size() || mb == 0 || mb > (1ull << 30)) {
        throw StoreError("sqlite " + path + ": max_size_mb: '" + v +
                         "' is not a whole number of MiB between 1 and 2^30");
      }
      options.max_size_bytes = mb << 20;
    } else {
      throw StoreError("sqlite " + path + ": unknown option '" + option +
                       "' (known: synchronous=normal, synchronous=full, max_size_mb=N)");
    }
  }
  return std::make_unique<SqliteStore>(path, options);
}

}  // namespace landmarc::hub::detail
