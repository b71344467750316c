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
#include <charconv>
#include <cmath>
#include <cstring>

#include "store_common.hpp"

namespace landmarc::hub::detail {
namespace {

constexpr const char* kSchema = R"sql(
-- Rows in arrival order (a batch appends at the end of the table). Every
-- lookup goes through one index keyed by 2-second slots of event time,
-- then tag, then time: a batch touches only the index pages of the current
-- slot (not one page per tag, which made the log grow by a page per
-- update), a tag's track seeks once per slot, and time ranges (at_instant,
-- retention) are ranges of slots. It also rejects a repeat of
-- (tag_id, event_ns).
CREATE TABLE IF NOT EXISTS locations (
  tag_id      TEXT    NOT NULL,
  event_ns    INTEGER NOT NULL,
  received_ns INTEGER NOT NULL,
  x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
  accuracy_m  REAL    NOT NULL,
  provider_id TEXT    NOT NULL,
  algorithm   TEXT    NOT NULL
);
CREATE UNIQUE INDEX IF NOT EXISTS locations_slot_tag
  ON locations (event_ns / 2000000000, tag_id, event_ns);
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
)sql";

constexpr std::int64_t kSlotNs = 2'000'000'000;  // the index's slot width (schema)

constexpr const char* kLocationColumns =
    "tag_id, event_ns, received_ns, x, y, z, accuracy_m, provider_id, algorithm";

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
  explicit Use(sqlite3_stmt* s) : s_(s) {}
  Use(const Use&) = delete;
  Use& operator=(const Use&) = delete;
  ~Use() {
    sqlite3_reset(s_);
    sqlite3_clear_bindings(s_);
  }

 private:
  sqlite3_stmt* s_;
};

std::string column_text(sqlite3_stmt* s, int i) {
  const auto* p = reinterpret_cast<const char*>(sqlite3_column_text(s, i));
  return p ? std::string(p, static_cast<std::size_t>(sqlite3_column_bytes(s, i))) : std::string();
}

LocationRecord read_location(sqlite3_stmt* s) {
  LocationRecord r;
  r.tag_id = column_text(s, 0);
  r.event_ns = sqlite3_column_int64(s, 1);
  r.received_ns = sqlite3_column_int64(s, 2);
  r.x = sqlite3_column_double(s, 3);
  r.y = sqlite3_column_double(s, 4);
  r.z = sqlite3_column_double(s, 5);
  r.accuracy_m = sqlite3_column_double(s, 6);
  r.provider_id = column_text(s, 7);
  r.algorithm = column_text(s, 8);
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
      exec(kSchema, "create the schema");
      prepare(insert_location_, std::string("INSERT OR IGNORE INTO locations (") +
                                    kLocationColumns +
                                    ") VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)");
      prepare(insert_event_,
              "INSERT INTO fence_events (zone_id, tag_id, kind, event_ns, x, y, z) "
              "VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)");
      prepare(track_, std::string("SELECT ") + kLocationColumns +
                          " FROM locations INDEXED BY locations_slot_tag "
                          "WHERE event_ns / 2000000000 = ?1 AND tag_id = ?2 "
                          "AND event_ns BETWEEN ?3 AND ?4 ORDER BY event_ns");
      prepare(time_span_,
              "SELECT (SELECT event_ns / 2000000000 AS s FROM locations ORDER BY s LIMIT 1), "
              "(SELECT event_ns / 2000000000 AS s FROM locations ORDER BY s DESC LIMIT 1)");
      // The bare columns come from the row holding max(event_ns) (SQLite).
      prepare(at_instant_,
              "SELECT tag_id, max(event_ns), received_ns, x, y, z, accuracy_m, provider_id, "
              "algorithm FROM locations INDEXED BY locations_slot_tag "
              "WHERE event_ns / 2000000000 BETWEEN ?1 / 2000000000 AND ?2 / 2000000000 "
              "AND event_ns BETWEEN ?1 AND ?2 GROUP BY tag_id ORDER BY tag_id");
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
      prepare(commit_, "COMMIT");
    } catch (...) {
      close();
      throw;
    }
  }

  ~SqliteStore() override { close(); }

  std::size_t append_locations(std::span<const LocationRecord> batch) override {
    std::vector<std::size_t> rows = storable_locations(batch);
    if (rows.empty()) return 0;
    // In index order, the batch's index updates sweep the slot once.
    std::sort(rows.begin(), rows.end(), [&](std::size_t a, std::size_t b) {
      const LocationRecord& ra = batch[a];
      const LocationRecord& rb = batch[b];
      const std::int64_t sa = ra.event_ns / kSlotNs, sb = rb.event_ns / kSlotNs;
      if (sa != sb) return sa < sb;
      if (const int c = ra.tag_id.compare(rb.tag_id); c != 0) return c < 0;
      return ra.event_ns < rb.event_ns;
    });
    std::size_t stored = 0;
    transaction("append_locations", [&] {
      stored = 0;
      sqlite3_stmt* s = insert_location_.get();
      for (std::size_t i : rows) {
        const LocationRecord& r = batch[i];
        Use use(s);
        bind_text(s, 1, r.tag_id);
        sqlite3_bind_int64(s, 2, r.event_ns);
        sqlite3_bind_int64(s, 3, r.received_ns);
        sqlite3_bind_double(s, 4, r.x);
        sqlite3_bind_double(s, 5, r.y);
        sqlite3_bind_double(s, 6, r.z);
        sqlite3_bind_double(s, 7, stored_accuracy(r.accuracy_m));
        bind_text(s, 8, r.provider_id);
        bind_text(s, 9, r.algorithm);
        step_done(s, "append_locations");
        stored += static_cast<std::size_t>(sqlite3_changes(db_));
      }
    });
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
    {
      // Only the slots of the stored span are searched.
      sqlite3_stmt* span = time_span_.get();
      Use use(span);
      if (!step_row(span, "track") || sqlite3_column_type(span, 0) == SQLITE_NULL) return out;
      // Slots truncate toward zero, so slot 0 spans (-2 s, 2 s).
      const std::int64_t lo = sqlite3_column_int64(span, 0), hi = sqlite3_column_int64(span, 1);
      if (lo > 0) from_ns = std::max<std::int64_t>(from_ns, lo * kSlotNs);
      if (hi < 0) to_ns = std::min<std::int64_t>(to_ns, hi * kSlotNs);
      if (hi >= 0 && hi < INT64_MAX / kSlotNs - 1)
        to_ns = std::min<std::int64_t>(to_ns, (hi + 1) * kSlotNs - 1);
    }
    // One seek per slot, each answering in time order (no sort).
    sqlite3_stmt* s = track_.get();
    for (std::int64_t slot = from_ns / kSlotNs, last = to_ns / kSlotNs;
         slot <= last && out.size() < limit; ++slot) {
      Use use(s);
      sqlite3_bind_int64(s, 1, slot);
      bind_text(s, 2, tag_id);
      sqlite3_bind_int64(s, 3, from_ns);
      sqlite3_bind_int64(s, 4, to_ns);
      while (out.size() < limit && step_row(s, "track")) out.push_back(read_location(s));
    }
    return out;
  }

  std::vector<LocationRecord> at_instant(std::int64_t at_ns, std::int64_t max_age_ns) override {
    std::vector<LocationRecord> out;
    sqlite3_stmt* s = at_instant_.get();
    Use use(s);
    const std::int64_t from = instant_from(at_ns, max_age_ns);
    sqlite3_bind_int64(s, 1, from);
    sqlite3_bind_int64(s, 2, at_ns);
    while (step_row(s, "at_instant")) out.push_back(read_location(s));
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
        removed += exec_count(
            "DELETE FROM locations WHERE event_ns / 2000000000 <= " + std::to_string(cutoff) +
            " / 2000000000 AND event_ns < " + std::to_string(cutoff));
        removed +=
            exec_count("DELETE FROM fence_events WHERE event_ns < " + std::to_string(cutoff));
      });
    }
    if (rule.max_bytes > 0) {
      // Oldest first, in rounds of whole slots: deleting frees whole pages of
      // the arrival-ordered table, the estimate is refined each round.
      for (int round = 0; round < 16; ++round) {
        const std::uint64_t used = used_bytes();
        if (used <= rule.max_bytes) break;
        const auto rows = static_cast<std::uint64_t>(query_int("SELECT count(*) FROM locations"));
        if (rows == 0) break;
        const double per_row = static_cast<double>(used) / static_cast<double>(rows);
        auto n = static_cast<std::uint64_t>(
                     std::ceil(static_cast<double>(used - rule.max_bytes) / per_row * 1.05)) +
                 1;
        n = std::min(n, rows);
        transaction("apply_retention", [&] {
          // The slots before the one holding the (n+1)-th oldest row (at
          // least the oldest slot, so every round makes progress).
          const std::string slot_of_nth =
              "(SELECT event_ns / 2000000000 AS s FROM locations ORDER BY s LIMIT 1 OFFSET " +
              std::to_string(n) + ")";
          const std::string oldest_slot =
              "(SELECT event_ns / 2000000000 AS s FROM locations ORDER BY s LIMIT 1)";
          removed +=
              exec_count(n >= rows ? std::string("DELETE FROM locations")
                                   : "DELETE FROM locations WHERE event_ns / 2000000000 < max(" +
                                         slot_of_nth + ", " + oldest_slot + " + 1)");
          removed += exec_count("DELETE FROM fence_events WHERE event_ns < coalesce(" +
                                oldest_slot + " * 2000000000, 9223372036854775807)");
        });
        exec("PRAGMA incremental_vacuum", "incremental vacuum");
      }
    }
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
    for (Statement* s :
         {&insert_location_, &insert_event_, &track_, &time_span_, &at_instant_, &zone_events_,
          &all_events_, &put_zone_, &delete_zone_, &zones_, &begin_, &commit_}) {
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
    try {
      body();
      Use use(commit_.get());
      step_done(commit_.get(), what);
    } catch (...) {
      if (sqlite3_get_autocommit(db_) == 0)
        sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
      throw;
    }
  }

  std::string path_;
  sqlite3* db_ = nullptr;
  Statement insert_location_, insert_event_, track_, time_span_, at_instant_, zone_events_,
      all_events_, put_zone_, delete_zone_, zones_, begin_, commit_;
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
