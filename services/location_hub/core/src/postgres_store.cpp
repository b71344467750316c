// The shared history store on PostgreSQL (libpq): the same tables and
// answers as the SQLite store. A batch is one statement, so one round trip
// and one transaction: a prepared INSERT ... SELECT FROM unnest() of one
// array per column, ON CONFLICT DO NOTHING, so several hubs may write the
// same history and a re-sent batch is harmless. Durability is the server's: with its default
// synchronous_commit=on a batch is on the server's disk when append returns.

#include <libpq-fe.h>

#include <algorithm>
#include <bit>
#include <charconv>
#include <cmath>
#include <cstring>

#include "store_common.hpp"

namespace landmarc::hub::detail {
namespace {

constexpr const char* kSchema = R"sql(
CREATE TABLE IF NOT EXISTS locations (
  tag_id      text COLLATE "C" NOT NULL,
  event_ns    bigint           NOT NULL,
  received_ns bigint           NOT NULL,
  x double precision NOT NULL, y double precision NOT NULL, z double precision NOT NULL,
  accuracy_m  double precision NOT NULL,
  provider_id text COLLATE "C" NOT NULL,
  algorithm   text COLLATE "C" NOT NULL
);
CREATE UNIQUE INDEX IF NOT EXISTS locations_tag_time ON locations (tag_id, event_ns);
-- Time ranges (at_instant, retention) use a BRIN index: rows arrive in
-- about event-time order, so block ranges of the heap cover narrow time
-- ranges, and it costs next to nothing to keep (a B-tree on event_ns, the
-- earlier layout, is dropped: the same answers, a second tree to update
-- per row).
CREATE INDEX IF NOT EXISTS locations_time_brin ON locations USING brin (event_ns)
  WITH (pages_per_range = 16);
DROP INDEX IF EXISTS locations_time;
CREATE TABLE IF NOT EXISTS fence_events (
  id       bigserial PRIMARY KEY,
  zone_id  text COLLATE "C" NOT NULL,
  tag_id   text COLLATE "C" NOT NULL,
  kind     text NOT NULL CHECK (kind IN ('entry', 'exit')),
  event_ns bigint NOT NULL,
  x double precision NOT NULL, y double precision NOT NULL, z double precision NOT NULL
);
CREATE INDEX IF NOT EXISTS fence_events_zone_time ON fence_events (zone_id, event_ns);
CREATE INDEX IF NOT EXISTS fence_events_time ON fence_events (event_ns);
CREATE TABLE IF NOT EXISTS zones (
  id       text COLLATE "C" PRIMARY KEY,
  revision bigint NOT NULL,
  body     text   NOT NULL
);
)sql";

constexpr const char* kLocationColumns =
    "tag_id, event_ns, received_ns, x, y, z, accuracy_m, provider_id, algorithm";
constexpr const char* kEventColumns = "zone_id, tag_id, kind, event_ns, x, y, z";
// Serialises schema creation between hubs starting at once.
constexpr const char* kSchemaLock = "7405923117";

struct ResultDeleter {
  void operator()(PGresult* r) const { PQclear(r); }
};
using Result = std::unique_ptr<PGresult, ResultDeleter>;

// COPY text format: backslash, tab, newline and carriage return escaped.
void append_copy_text(std::string& out, const std::string& v) {
  for (char c : v) {
    switch (c) {
      case '\\':
        out += "\\\\";
        break;
      case '\t':
        out += "\\t";
        break;
      case '\n':
        out += "\\n";
        break;
      case '\r':
        out += "\\r";
        break;
      default:
        out += c;
    }
  }
}

// Element types of the arrays sent (pg_type OIDs, fixed since PostgreSQL 7).
constexpr std::uint32_t kInt8Oid = 20, kTextOid = 25, kFloat8Oid = 701;

// A one-dimensional array in PostgreSQL's binary format: dimensions, no
// nulls, the element type, then each element as its length and its bytes,
// numbers big-endian.
class BinaryArray {
 public:
  BinaryArray(std::uint32_t element_oid, std::size_t n) {
    data_.reserve(20 + n * 16);
    put32(1);  // dimensions
    put32(0);  // no nulls
    put32(element_oid);
    put32(static_cast<std::uint32_t>(n));
    put32(1);  // lower bound
  }
  void add(const std::string& v) {
    put32(static_cast<std::uint32_t>(v.size()));
    data_.append(v);
  }
  void add(std::int64_t v) {
    put32(8);
    put64(static_cast<std::uint64_t>(v));
  }
  void add(double v) {
    put32(8);
    put64(std::bit_cast<std::uint64_t>(v));
  }
  std::string bytes() && { return std::move(data_); }

 private:
  void put32(std::uint32_t v) {
    for (int shift = 24; shift >= 0; shift -= 8) data_ += static_cast<char>((v >> shift) & 0xff);
  }
  void put64(std::uint64_t v) {
    for (int shift = 56; shift >= 0; shift -= 8) data_ += static_cast<char>((v >> shift) & 0xff);
  }
  std::string data_;
};

template <typename T>
void append_number(std::string& out, T v) {
  char buf[32];
  auto res = std::to_chars(buf, buf + sizeof buf, v);
  out.append(buf, res.ptr);
}

std::string to_text(std::int64_t v) {
  std::string s;
  append_number(s, v);
  return s;
}

std::int64_t int_at(PGresult* r, int row, int col) {
  const char* p = PQgetvalue(r, row, col);
  std::int64_t v = 0;
  std::from_chars(p, p + PQgetlength(r, row, col), v);
  return v;
}

double double_at(PGresult* r, int row, int col) {
  const char* p = PQgetvalue(r, row, col);
  double v = 0.0;
  std::from_chars(p, p + PQgetlength(r, row, col), v);
  return v;
}

std::string text_at(PGresult* r, int row, int col) {
  return std::string(PQgetvalue(r, row, col), static_cast<std::size_t>(PQgetlength(r, row, col)));
}

std::string limit_text(std::size_t limit) {
  return to_text(limit > static_cast<std::size_t>(INT64_MAX) ? INT64_MAX
                                                             : static_cast<std::int64_t>(limit));
}

class PostgresStore final : public HistoryStore {
 public:
  explicit PostgresStore(const std::string& url) : url_(url), name_(redact_url(url)) {
    conn_ = PQconnectdb(url.c_str());
    if (!conn_ || PQstatus(conn_) != CONNECTION_OK) {
      std::string msg = conn_ ? PQerrorMessage(conn_) : "out of memory";
      PQfinish(conn_);
      conn_ = nullptr;
      throw StoreError("postgresql " + name_ + ": cannot connect: " + trim(msg));
    }
    // Server notices ("already exists, skipping") are not errors; errors
    // come back in results and are thrown.
    PQsetNoticeProcessor(
        conn_, [](void*, const char*) {}, nullptr);
    try {
      exec("SELECT pg_advisory_lock(" + std::string(kSchemaLock) + ")", PGRES_TUPLES_OK, "lock");
      try {
        exec(kSchema, PGRES_COMMAND_OK, "create the schema");
      } catch (...) {
        PQclear(PQexec(conn_, "SELECT pg_advisory_unlock(7405923117)"));
        throw;
      }
      exec("SELECT pg_advisory_unlock(" + std::string(kSchemaLock) + ")", PGRES_TUPLES_OK,
           "unlock");
      prepare_session();
    } catch (...) {
      PQfinish(conn_);
      conn_ = nullptr;
      throw;
    }
  }

  ~PostgresStore() override { PQfinish(conn_); }

  std::size_t append_locations(std::span<const LocationRecord> batch) override {
    std::vector<std::size_t> rows = storable_locations(batch);
    if (rows.empty()) return 0;
    // In key order the rows walk the unique index's leaves in one direction.
    std::sort(rows.begin(), rows.end(), [&](std::size_t a, std::size_t b) {
      const int c = batch[a].tag_id.compare(batch[b].tag_id);
      return c < 0 || (c == 0 && batch[a].event_ns < batch[b].event_ns);
    });
    // One array per column in the binary format (nothing for the server to
    // parse), sent as the parameters of one prepared INSERT: one round trip
    // and one commit per batch.
    std::vector<BinaryArray> arrays;
    for (std::uint32_t oid : {kTextOid, kInt8Oid, kInt8Oid, kFloat8Oid, kFloat8Oid, kFloat8Oid,
                              kFloat8Oid, kTextOid, kTextOid})
      arrays.emplace_back(oid, rows.size());
    for (std::size_t i : rows) {
      const LocationRecord& r = batch[i];
      arrays[0].add(r.tag_id);
      arrays[1].add(r.event_ns);
      arrays[2].add(r.received_ns);
      arrays[3].add(r.x);
      arrays[4].add(r.y);
      arrays[5].add(r.z);
      arrays[6].add(stored_accuracy(r.accuracy_m));
      arrays[7].add(r.provider_id);
      arrays[8].add(r.algorithm);
    }
    std::vector<std::string> columns;
    for (auto& a : arrays) columns.push_back(std::move(a).bytes());
    // A plain INSERT searches the unique index once per row, ON CONFLICT
    // twice (the check, then the insert). So batches go in plainly while
    // they hold no stored key; a batch that does is refused whole by the
    // index (nothing stored) and sent again with ON CONFLICT DO NOTHING,
    // which the next kConflictBatches batches use too (repeats come in runs:
    // a re-sent batch, a second locator's copies).
    if (conflict_batches_left_ == 0) {
      ensure_connected();
      Result r = run_params("append_locations_plain", columns, /*binary=*/true);
      const ExecStatusType status = r ? PQresultStatus(r.get()) : PGRES_FATAL_ERROR;
      if (status == PGRES_COMMAND_OK)
        return static_cast<std::size_t>(std::strtoull(PQcmdTuples(r.get()), nullptr, 10));
      const char* state = r ? PQresultErrorField(r.get(), PG_DIAG_SQLSTATE) : nullptr;
      if (!state || std::strcmp(state, "23505") != 0) fail("append_locations", r.get());
      conflict_batches_left_ = kConflictBatches;
    } else {
      --conflict_batches_left_;
    }
    Result r = run_params("append_locations", columns, /*binary=*/true);
    if (!r || PQresultStatus(r.get()) != PGRES_COMMAND_OK) fail("append_locations", r.get());
    return static_cast<std::size_t>(std::strtoull(PQcmdTuples(r.get()), nullptr, 10));
  }

  void append_events(std::span<const FenceEventRecord> batch) override {
    if (batch.empty()) return;
    std::string data;
    for (const FenceEventRecord& e : batch) {
      append_copy_text(data, e.zone_id);
      data += '\t';
      append_copy_text(data, e.tag_id);
      data += e.kind == FenceEventRecord::Kind::Exit ? "\texit\t" : "\tentry\t";
      append_number(data, e.event_ns);
      for (double v : {e.x, e.y, e.z}) {
        data += '\t';
        append_number(data, v);
      }
      data += '\n';
    }
    // The serial id keeps the batch order, as SQLite's rowid does.
    transaction("append_events", [&] {
      copy_in(std::string("COPY fence_events (") + kEventColumns + ") FROM STDIN", data,
              "append_events");
    });
  }

  std::vector<LocationRecord> track(const std::string& tag_id, std::int64_t from_ns,
                                    std::int64_t to_ns, std::size_t limit) override {
    return locations(run("track", {tag_id, to_text(from_ns), to_text(to_ns), limit_text(limit)}));
  }

  std::vector<LocationRecord> at_instant(std::int64_t at_ns, std::int64_t max_age_ns) override {
    const std::int64_t from = instant_from(at_ns, max_age_ns);
    return locations(run("at_instant", {to_text(from), to_text(at_ns)}));
  }

  std::vector<FenceEventRecord> events(const std::string& zone_id, std::int64_t from_ns,
                                       std::int64_t to_ns, std::size_t limit) override {
    Result r =
        zone_id.empty()
            ? run("all_events", {to_text(from_ns), to_text(to_ns), limit_text(limit)})
            : run("zone_events", {zone_id, to_text(from_ns), to_text(to_ns), limit_text(limit)});
    std::vector<FenceEventRecord> out;
    for (int i = 0, n = PQntuples(r.get()); i < n; ++i) {
      FenceEventRecord e;
      e.zone_id = text_at(r.get(), i, 0);
      e.tag_id = text_at(r.get(), i, 1);
      e.kind = text_at(r.get(), i, 2) == "exit" ? FenceEventRecord::Kind::Exit
                                                : FenceEventRecord::Kind::Entry;
      e.event_ns = int_at(r.get(), i, 3);
      e.x = double_at(r.get(), i, 4);
      e.y = double_at(r.get(), i, 5);
      e.z = double_at(r.get(), i, 6);
      out.push_back(std::move(e));
    }
    return out;
  }

  void put_zone(const Zone& zone) override {
    run("put_zone", {zone.id, to_text(zone.revision), zone_to_json(zone)}, PGRES_COMMAND_OK);
  }

  bool delete_zone(const std::string& id) override {
    Result r = run("delete_zone", {id}, PGRES_COMMAND_OK);
    return std::strtoull(PQcmdTuples(r.get()), nullptr, 10) > 0;
  }

  std::vector<Zone> zones() override {
    Result r = run("zones", {});
    std::vector<Zone> out;
    for (int i = 0, n = PQntuples(r.get()); i < n; ++i)
      out.push_back(zone_from_json(text_at(r.get(), i, 0)));
    return out;
  }

  std::uint64_t apply_retention(const Retention& rule, std::int64_t now_ns) override {
    ensure_connected();
    std::uint64_t removed = 0;
    if (const std::int64_t cutoff = retention_cutoff(rule, now_ns); cutoff != INT64_MIN) {
      transaction("apply_retention", [&] {
        removed += exec_count("DELETE FROM locations WHERE event_ns < " + to_text(cutoff));
        removed += exec_count("DELETE FROM fence_events WHERE event_ns < " + to_text(cutoff));
      });
    }
    if (rule.max_bytes > 0) {
      // PostgreSQL reuses freed space rather than shrinking its files, so
      // the rows kept are sized from the bytes per row the tables hold now.
      const std::uint64_t used = size_bytes();
      if (used > rule.max_bytes) {
        Result c = exec("SELECT count(*) FROM locations", PGRES_TUPLES_OK, "apply_retention");
        const auto rows = static_cast<std::uint64_t>(int_at(c.get(), 0, 0));
        if (rows > 0) {
          const double per_row = static_cast<double>(used) / static_cast<double>(rows);
          const auto keep =
              static_cast<std::uint64_t>(static_cast<double>(rule.max_bytes) / per_row);
          if (keep < rows) {
            transaction("apply_retention", [&] {
              removed += exec_count(
                  "DELETE FROM locations WHERE ctid IN (SELECT ctid FROM locations "
                  "ORDER BY event_ns LIMIT " +
                  to_text(static_cast<std::int64_t>(rows - keep)) + ")");
              removed += exec_count(
                  "DELETE FROM fence_events WHERE event_ns < "
                  "(SELECT coalesce(min(event_ns), 9223372036854775807) FROM locations)");
            });
          }
        }
      }
    }
    if (removed > 0) exec("VACUUM locations, fence_events", PGRES_COMMAND_OK, "vacuum");
    return removed;
  }

  std::uint64_t size_bytes() override {
    ensure_connected();
    Result r = exec(
        "SELECT pg_total_relation_size('locations') + pg_total_relation_size('fence_events') + "
        "pg_total_relation_size('zones')",
        PGRES_TUPLES_OK, "size_bytes");
    return static_cast<std::uint64_t>(int_at(r.get(), 0, 0));
  }

  std::string kind() const override { return "postgresql"; }

 private:
  static std::string trim(std::string s) {
    while (!s.empty() && (s.back() == '\n' || s.back() == ' ')) s.pop_back();
    return s;
  }

  [[noreturn]] void fail(const std::string& what, PGresult* r) const {
    std::string msg = r ? PQresultErrorMessage(r) : "";
    if (msg.empty()) msg = PQerrorMessage(conn_);
    std::string hint;
    if (const char* state = r ? PQresultErrorField(r, PG_DIAG_SQLSTATE) : nullptr) {
      if (std::strcmp(state, "53100") == 0) hint = " (no space left on the server's disk)";
      if (std::strcmp(state, "25006") == 0) hint = " (the server is read-only, e.g. a standby)";
    }
    if (PQstatus(conn_) == CONNECTION_BAD) hint += " (connection lost; the next call reconnects)";
    throw StoreError("postgresql " + name_ + ": " + what + ": " + trim(msg) + hint);
  }

  // After a lost connection, one reconnect; the session's prepared state is rebuilt.
  void ensure_connected() {
    if (PQstatus(conn_) == CONNECTION_OK) return;
    PQreset(conn_);
    if (PQstatus(conn_) != CONNECTION_OK) {
      throw StoreError("postgresql " + name_ +
                       ": connection lost and reconnecting failed: " + trim(PQerrorMessage(conn_)));
    }
    prepare_session();
  }

  void prepare_session() {
    const std::string loc = kLocationColumns;
    // A statement on its own is a transaction: the batch is stored whole or
    // not at all. unnest() keeps the arrays' order, so of a repeated
    // (tag_id, event_ns) the first is kept, as in SQLite.
    const std::string insert =
        "INSERT INTO locations (" + loc +
        ") SELECT * FROM unnest($1::text[], $2::int8[], $3::int8[], $4::float8[], "
        "$5::float8[], $6::float8[], $7::float8[], $8::text[], $9::text[])";
    prepare("append_locations_plain", insert);
    prepare("append_locations", insert + " ON CONFLICT DO NOTHING");
    prepare("track", "SELECT " + loc +
                         " FROM locations WHERE tag_id = $1 AND event_ns BETWEEN $2 AND $3 "
                         "ORDER BY event_ns LIMIT $4");
    prepare("at_instant", "SELECT DISTINCT ON (tag_id) " + loc +
                              " FROM locations WHERE event_ns BETWEEN $1 AND $2 "
                              "ORDER BY tag_id, event_ns DESC");
    const std::string ev = kEventColumns;
    prepare("zone_events", "SELECT " + ev +
                               " FROM fence_events WHERE zone_id = $1 AND event_ns BETWEEN $2 AND "
                               "$3 ORDER BY event_ns, id LIMIT $4");
    prepare("all_events", "SELECT " + ev +
                              " FROM fence_events WHERE event_ns BETWEEN $1 AND $2 "
                              "ORDER BY event_ns, id LIMIT $3");
    prepare("put_zone",
            "INSERT INTO zones (id, revision, body) VALUES ($1, $2, $3) ON CONFLICT (id) DO "
            "UPDATE SET revision = EXCLUDED.revision, body = EXCLUDED.body");
    prepare("delete_zone", "DELETE FROM zones WHERE id = $1");
    prepare("zones", "SELECT body FROM zones ORDER BY id");
  }

  void prepare(const char* name, const std::string& sql) {
    Result r(PQprepare(conn_, name, sql.c_str(), 0, nullptr));
    if (!r || PQresultStatus(r.get()) != PGRES_COMMAND_OK)
      fail(std::string("prepare ") + name, r.get());
  }

  Result exec(const std::string& sql, ExecStatusType want, const char* what) {
    Result r(PQexec(conn_, sql.c_str()));
    if (!r || PQresultStatus(r.get()) != want) fail(what, r.get());
    return r;
  }

  std::uint64_t exec_count(const std::string& sql) {
    Result r = exec(sql, PGRES_COMMAND_OK, "apply_retention");
    return std::strtoull(PQcmdTuples(r.get()), nullptr, 10);
  }

  Result run(const char* name, const std::vector<std::string>& params,
             ExecStatusType want = PGRES_TUPLES_OK) {
    ensure_connected();
    Result r = run_params(name, params);
    if (!r || PQresultStatus(r.get()) != want) fail(name, r.get());
    return r;
  }

  // The prepared statement's result, unchecked; binary: every parameter
  // in the binary format (answers come as text either way).
  Result run_params(const char* name, const std::vector<std::string>& params, bool binary = false) {
    std::vector<const char*> values;
    std::vector<int> lengths, formats;
    for (const auto& p : params) {
      values.push_back(p.data());
      lengths.push_back(static_cast<int>(p.size()));
      formats.push_back(binary ? 1 : 0);
    }
    return Result(PQexecPrepared(conn_, name, static_cast<int>(values.size()), values.data(),
                                 lengths.data(), formats.data(), 0));
  }

  void copy_in(const std::string& sql, const std::string& data, const char* what) {
    Result start(PQexec(conn_, sql.c_str()));
    if (!start || PQresultStatus(start.get()) != PGRES_COPY_IN) fail(what, start.get());
    if (PQputCopyData(conn_, data.data(), static_cast<int>(data.size())) != 1 ||
        PQputCopyEnd(conn_, nullptr) != 1) {
      fail(what, nullptr);
    }
    Result end(PQgetResult(conn_));
    if (!end || PQresultStatus(end.get()) != PGRES_COMMAND_OK) {
      while (PGresult* rest = PQgetResult(conn_)) PQclear(rest);
      fail(what, end.get());
    }
    while (PGresult* rest = PQgetResult(conn_)) PQclear(rest);
  }

  template <typename Body>
  void transaction(const char* what, Body&& body) {
    ensure_connected();
    exec("BEGIN", PGRES_COMMAND_OK, what);
    try {
      body();
      exec("COMMIT", PGRES_COMMAND_OK, what);
    } catch (...) {
      if (PQstatus(conn_) == CONNECTION_OK) PQclear(PQexec(conn_, "ROLLBACK"));
      throw;
    }
  }

  static std::vector<LocationRecord> locations(const Result& r) {
    std::vector<LocationRecord> out;
    for (int i = 0, n = PQntuples(r.get()); i < n; ++i) {
      LocationRecord l;
      l.tag_id = text_at(r.get(), i, 0);
      l.event_ns = int_at(r.get(), i, 1);
      l.received_ns = int_at(r.get(), i, 2);
      l.x = double_at(r.get(), i, 3);
      l.y = double_at(r.get(), i, 4);
      l.z = double_at(r.get(), i, 5);
      l.accuracy_m = double_at(r.get(), i, 6);
      l.provider_id = text_at(r.get(), i, 7);
      l.algorithm = text_at(r.get(), i, 8);
      out.push_back(std::move(l));
    }
    return out;
  }

  static constexpr int kConflictBatches = 100;
  std::string url_;
  std::string name_;
  PGconn* conn_ = nullptr;
  int conflict_batches_left_ = 0;  // batches still sent with ON CONFLICT
};

}  // namespace

std::unique_ptr<HistoryStore> open_postgres_store(const std::string& url) {
  return std::make_unique<PostgresStore>(url);
}

}  // namespace landmarc::hub::detail
