// The location hub's fence engine and history stores on a warehouse
// stream: fence evaluation per update with 1, 100 and 1,000 zones; updates stored
// per second (beside SQLite's own raw insert rate in the same run), the
// p99 of a one-tag one-hour track query with many rows stored, and the
// database bytes per million updates.
//
//   bench_hub_store [--tags 100000] [--updates 1000000] [--rows 10000000]
//                   [--batch-ms 100] [--queries 500] [--postgres URL | --start-postgres]
//
// The stream: --tags tags in a 300 m x 200 m warehouse, each reporting every
// 7.8 s (12,800 updates/s for 100,000 tags, so 10 M updates are about 13
// minutes of it), phases spread, in event-time order, written in batches of
// --batch-ms of stream time as the hub writes them. The raw rate is a
// prepared INSERT of the same records into a plain table (no index, no key)
// in one transaction, WAL and synchronous=NORMAL like the store.
#include <fmt/format.h>
#include <sqlite3.h>
#include <time.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <numeric>
#include <queue>
#include <random>
#include <sstream>
#include <vector>

#include "landmarc/hub/fences.hpp"
#include "landmarc/hub/history_store.hpp"
#include "pg_server.hpp"

namespace {

namespace fs = std::filesystem;
using landmarc::hub::HistoryStore;
using landmarc::hub::LocationRecord;
using Clock = std::chrono::steady_clock;

constexpr double kPeriodS = 7.8;
constexpr std::int64_t kStartNs = 1'760'000'000'000'000'000;

// Wall time and this thread's CPU time since construction: on a shared
// machine the wall time also counts the time other processes held the
// core. (PostgreSQL's work is in the server process, so only its wall
// rate means anything.)
class Stopwatch {
 public:
  Stopwatch() : wall0_(Clock::now()), cpu0_(cpu_now()) {}
  double wall_s() const { return std::chrono::duration<double>(Clock::now() - wall0_).count(); }
  double cpu_s() const { return cpu_now() - cpu0_; }

 private:
  static double cpu_now() {
    timespec ts{};
    ::clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
    return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
  }
  Clock::time_point wall0_;
  double cpu0_;
};

struct Rate {
  double wall = 0, cpu = 0;  // per second of wall time, of this thread's CPU time
};

// CPU seconds used so far by a process and its live children (a
// PostgreSQL server: the postmaster, its backends and helpers), from /proc.
double process_tree_cpu_s(int root) {
  if (root <= 0) return 0;
  const double tick = static_cast<double>(sysconf(_SC_CLK_TCK));
  double total = 0;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator("/proc", ec)) {
    const std::string name = e.path().filename().string();
    if (name.empty() || name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::ifstream in(e.path() / "stat");
    std::string line;
    if (!std::getline(in, line)) continue;
    const auto close = line.rfind(')');
    if (close == std::string::npos) continue;
    // After "pid (comm)": state ppid ... utime (14th field) stime (15th).
    std::istringstream rest(line.substr(close + 2));
    std::string state;
    long ppid = 0;
    rest >> state >> ppid;
    std::string skip;
    for (int i = 0; i < 9; ++i) rest >> skip;
    double utime = 0, stime = 0;
    rest >> utime >> stime;
    if (std::stol(name) == root || ppid == root) total += (utime + stime) / tick;
  }
  return total;
}

// The warehouse stream, generated batch by batch (10 M records would not
// fit in memory comfortably). Each interval between a tag's reports is the
// period +-10 % at random, as active tags randomise their beacon interval
// against collisions: the tags' order changes from round to round, as on a
// real site (a fixed order would let stores profit from it unrealistically).
class Stream {
 public:
  Stream(int tags, double batch_ms) : batch_ns_(static_cast<std::int64_t>(batch_ms * 1e6)) {
    std::mt19937_64 rng(2024);
    std::uniform_real_distribution<double> ux(0, 300), uy(0, 200);
    const auto period_ns = static_cast<std::int64_t>(kPeriodS * 1e9);
    for (int t = 0; t < tags; ++t) {
      tags_.push_back({fmt::format("pallet-{:06}", t), ux(rng), uy(rng)});
      due_.push(
          {kStartNs + static_cast<std::int64_t>(rng() % static_cast<std::uint64_t>(period_ns)),
           static_cast<std::size_t>(t)});
    }
  }

  // The next batch_ms of the stream (event time).
  const std::vector<LocationRecord>& next() {
    batch_.clear();
    const std::int64_t end = window_end_ += batch_ns_;
    while (due_.top().first < end) {
      const auto [ev, i] = due_.top();
      due_.pop();
      Tag& t = tags_[i];
      t.x = std::clamp(t.x + step_(rng_), 0.0, 300.0);
      t.y = std::clamp(t.y + step_(rng_), 0.0, 200.0);
      LocationRecord r;
      r.tag_id = t.id;
      r.x = t.x;
      r.y = t.y;
      r.z = 1.2;
      r.event_ns = ev;
      r.received_ns = ev + 3'000'000;
      r.accuracy_m = 1.5;
      r.provider_id = "locator-1";
      r.algorithm = "landmarc";
      batch_.push_back(std::move(r));
      due_.push({ev + static_cast<std::int64_t>(kPeriodS * 1e9 * jitter_(rng_)), i});
    }
    return batch_;
  }

  const std::string& tag(std::size_t i) const { return tags_[i % tags_.size()].id; }
  std::int64_t now_ns() const { return window_end_; }

 private:
  struct Tag {
    std::string id;
    double x, y;
  };
  using Due = std::pair<std::int64_t, std::size_t>;  // next report, tag
  std::vector<Tag> tags_;
  std::priority_queue<Due, std::vector<Due>, std::greater<>> due_;
  std::vector<LocationRecord> batch_;
  std::int64_t batch_ns_, window_end_ = kStartNs;
  std::mt19937_64 rng_{7};
  std::uniform_real_distribution<double> step_{-0.8, 0.8}, jitter_{0.9, 1.1};
};

void check(int rc, sqlite3* db, const char* what) {
  if (rc != SQLITE_OK && rc != SQLITE_DONE && rc != SQLITE_ROW) {
    throw std::runtime_error(fmt::format("raw sqlite: {}: {}", what, sqlite3_errmsg(db)));
  }
}

// SQLite's own rate: a prepared INSERT of `per_statement` rows stepped in
// a loop into a plain table, one transaction, with the store's page size,
// log and sync settings.
Rate raw_sqlite_rate(const fs::path& path, int tags, double batch_ms, std::uint64_t updates,
                     int per_statement) {
  Stream stream(tags, batch_ms);
  std::vector<LocationRecord> all;
  all.reserve(updates);
  while (all.size() < updates) {
    for (const auto& r : stream.next()) {
      if (all.size() < updates) all.push_back(r);
    }
  }
  sqlite3* db = nullptr;
  check(sqlite3_open(path.c_str(), &db), db, "open");
  check(sqlite3_exec(db,
                     "PRAGMA page_size=4096; PRAGMA journal_mode=WAL; PRAGMA synchronous=NORMAL; "
                     "PRAGMA cache_size=-65536; PRAGMA journal_size_limit=67108864; "
                     "PRAGMA wal_autocheckpoint=4096; "
                     "CREATE TABLE plain (tag_id TEXT, event_ns INTEGER, received_ns INTEGER, "
                     "x REAL, y REAL, z REAL, accuracy_m REAL, provider_id TEXT, algorithm TEXT)",
                     nullptr, nullptr, nullptr),
        db, "schema");
  std::string sql = "INSERT INTO plain VALUES ";
  for (int i = 0; i < per_statement; ++i) sql += i ? ",(?,?,?,?,?,?,?,?,?)" : "(?,?,?,?,?,?,?,?,?)";
  sqlite3_stmt* s = nullptr;
  check(sqlite3_prepare_v2(db, sql.c_str(), -1, &s, nullptr), db, "prepare");
  const std::size_t whole = all.size() / static_cast<std::size_t>(per_statement) *
                            static_cast<std::size_t>(per_statement);
  const Stopwatch watch;
  check(sqlite3_exec(db, "BEGIN", nullptr, nullptr, nullptr), db, "begin");
  for (std::size_t i = 0; i < whole;) {
    for (int k = 0; k < per_statement; ++k, ++i) {
      const LocationRecord& r = all[i];
      const int p = 9 * k;
      sqlite3_bind_text(s, p + 1, r.tag_id.data(), static_cast<int>(r.tag_id.size()),
                        SQLITE_STATIC);
      sqlite3_bind_int64(s, p + 2, r.event_ns);
      sqlite3_bind_int64(s, p + 3, r.received_ns);
      sqlite3_bind_double(s, p + 4, r.x);
      sqlite3_bind_double(s, p + 5, r.y);
      sqlite3_bind_double(s, p + 6, r.z);
      sqlite3_bind_double(s, p + 7, r.accuracy_m);
      sqlite3_bind_text(s, p + 8, r.provider_id.data(), static_cast<int>(r.provider_id.size()),
                        SQLITE_STATIC);
      sqlite3_bind_text(s, p + 9, r.algorithm.data(), static_cast<int>(r.algorithm.size()),
                        SQLITE_STATIC);
    }
    check(sqlite3_step(s), db, "insert");
    sqlite3_reset(s);
  }
  check(sqlite3_exec(db, "COMMIT", nullptr, nullptr, nullptr), db, "commit");
  const auto n = static_cast<double>(whole);
  const Rate rate{n / watch.wall_s(), n / watch.cpu_s()};
  sqlite3_finalize(s);
  sqlite3_close(db);
  return rate;
}

struct StoreFigures {
  Rate rate;                   // updates stored per second, first --updates
  double with_server_cpu = 0;  // the same per CPU second of this thread and the server
  double mean_batch = 0;       // updates per batch
  std::uint64_t rows = 0;      // rows when queried
  double p50_ms = 0, p99_ms = 0, max_ms = 0;
  std::size_t rows_per_query = 0;
  double bytes_per_million = 0;
};

StoreFigures measure(
    HistoryStore& store, int tags, double batch_ms, std::uint64_t updates, std::uint64_t rows,
    int queries, const std::function<std::uint64_t()>& bytes,
    const std::function<double()>& server_cpu = [] { return 0.0; }) {
  StoreFigures f;
  Stream stream(tags, batch_ms);
  const double server_cpu0 = server_cpu();
  std::uint64_t stored = 0, batches = 0;
  double busy = 0, busy_cpu = 0;
  const auto report_every = std::max<std::uint64_t>(rows / 10, 1);
  std::uint64_t next_report = report_every;
  while (stored < rows) {
    const auto& batch = stream.next();
    const Stopwatch watch;
    stored += store.append_locations(batch);
    const double dt = watch.wall_s(), dt_cpu = watch.cpu_s();
    if (stored <= updates || batches == 0) {
      busy += dt;
      busy_cpu += dt_cpu;
      ++batches;
      f.rate = {static_cast<double>(stored) / busy, static_cast<double>(stored) / busy_cpu};
      f.mean_batch = static_cast<double>(stored) / static_cast<double>(batches);
      f.with_server_cpu = static_cast<double>(stored) / (busy_cpu + server_cpu() - server_cpu0);
    }
    if (stored >= next_report) {
      std::cerr << fmt::format("  {}: {} rows stored\n", store.kind(), stored);
      next_report += report_every;
    }
  }
  f.rows = stored;
  // One tag, one hour ending at the newest data (the whole history when
  // less than an hour is stored).
  std::mt19937_64 rng(99);
  std::vector<double> ms;
  const std::int64_t to = stream.now_ns();
  const std::int64_t from = to - 3600LL * 1'000'000'000;
  std::size_t returned = 0;
  for (int q = 0; q < queries; ++q) {
    const std::string& tag = stream.tag(rng());
    const Stopwatch watch;
    returned += store.track(tag, from, to, 100000).size();
    ms.push_back(watch.wall_s() * 1e3);
  }
  std::sort(ms.begin(), ms.end());
  auto pct = [&](double p) {
    return ms[std::min(ms.size() - 1, static_cast<std::size_t>(p * ms.size()))];
  };
  f.p50_ms = pct(0.50);
  f.p99_ms = pct(0.99);
  f.max_ms = ms.back();
  f.rows_per_query = returned / static_cast<std::size_t>(queries);
  f.bytes_per_million = static_cast<double>(bytes()) / static_cast<double>(stored) * 1e6;
  return f;
}

// The raw anchors: the plain loop (one row per INSERT) and the fastest form.
struct RawRates {
  Rate plain, fastest;
};

void print(const std::string& name, const StoreFigures& f, const RawRates& raw, bool cpu,
           bool server_cpu = false) {
  std::cout << fmt::format(
      "{:<11} {:>10.0f} updates/s stored (batches of {:.0f}), {:.2f}x raw SQLite's fastest form, "
      "{:.2f}x its plain loop",
      name, f.rate.wall, f.mean_batch, f.rate.wall / raw.fastest.wall,
      f.rate.wall / raw.plain.wall);
  if (cpu) {
    std::cout << fmt::format("; per CPU second {:.0f}/s, {:.2f}x and {:.2f}x", f.rate.cpu,
                             f.rate.cpu / raw.fastest.cpu, f.rate.cpu / raw.plain.cpu);
  }
  if (server_cpu) {
    std::cout << fmt::format("; per CPU second of this thread and the server {:.0f}/s",
                             f.with_server_cpu);
  }
  std::cout
      << "\n"
      << fmt::format(
             "{:<11} track query, 1 tag 1 hour, {} rows stored: p50 {:.2f} ms, p99 {:.2f} ms, "
             "max {:.2f} ms ({} rows per answer)\n",
             name, f.rows, f.p50_ms, f.p99_ms, f.max_ms, f.rows_per_query)
      << fmt::format("{:<11} {:.1f} MB per million updates\n", name, f.bytes_per_million / 1e6);
}

// Fence evaluation per update: `zones` rooms tiling the warehouse (mixed
// polygons and circles, 0.5 m tolerance, 2 s exit delay), fed the stream.
void fence_figures(int tags, double batch_ms, std::uint64_t updates) {
  for (int zones : {1, 100, 1000}) {
    std::vector<landmarc::hub::Zone> set;
    const int cols = static_cast<int>(std::ceil(std::sqrt(zones * 1.5)));
    const int rows = (zones + cols - 1) / cols;
    const double w = 300.0 / cols, h = 200.0 / rows;
    for (int i = 0; i < zones; ++i) {
      landmarc::hub::Zone z;
      z.id = fmt::format("room-{:04}", i);
      const double x = (i % cols) * w, y = (i / cols) * h;
      if (i % 4 == 3) {
        z.shape = landmarc::hub::Zone::Shape::Circle;
        z.center = {x + w / 2, y + h / 2};
        z.radius_m = std::min(w, h) * 0.45;
      } else {
        z.polygon = {{x, y}, {x + w, y}, {x + w, y + h}, {x + w / 2, y + h * 0.8}, {x, y + h}};
      }
      z.tolerance_m = 0.5;
      z.exit_delay_s = 2;
      set.push_back(std::move(z));
    }
    landmarc::hub::FenceEngine engine;
    engine.set_zones(std::move(set));
    Stream stream(tags, batch_ms);
    std::uint64_t n = 0, events = 0;
    double cpu = 0, wall = 0;
    while (n < updates) {
      const auto& batch = stream.next();
      const Stopwatch watch;
      for (const auto& r : batch) events += engine.update(r).size();
      events += engine.expire(stream.now_ns()).size();
      cpu += watch.cpu_s();
      wall += watch.wall_s();
      n += batch.size();
    }
    std::cout << fmt::format(
        "fences     {:>5} zones: {:.2f} us per update ({:.0f} updates/s per CPU second, {:.0f} "
        "wall), {} events\n",
        zones, cpu / static_cast<double>(n) * 1e6, static_cast<double>(n) / cpu,
        static_cast<double>(n) / wall, events);
  }
}

// A file's page size, to show the raw runs used the store's.
std::int64_t sqlite_page_size(const fs::path& path) {
  sqlite3* db = nullptr;
  std::int64_t size = 0;
  sqlite3_stmt* s = nullptr;
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK &&
      sqlite3_prepare_v2(db, "PRAGMA page_size", -1, &s, nullptr) == SQLITE_OK &&
      sqlite3_step(s) == SQLITE_ROW) {
    size = sqlite3_column_int64(s, 0);
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return size;
}

std::uint64_t sqlite_file_bytes(const fs::path& path) {
  std::uint64_t total = 0;
  for (const char* suffix : {"", "-wal"}) {
    std::error_code ec;
    const auto n = fs::file_size(path.string() + suffix, ec);
    if (!ec) total += n;
  }
  return total;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"History store benchmark of the location hub (see docs/hub.md)"};
  int tags = 100000;
  std::uint64_t updates = 1'000'000, rows = 0;
  double batch_ms = 100;
  int queries = 500;
  std::string postgres_url, dir;
  bool start_postgres = false, no_fences = false;
  app.add_option("--tags", tags, "tags in the stream")->check(CLI::Range(1, 10'000'000));
  app.add_option("--updates", updates, "updates the store rates are measured on")
      ->check(CLI::PositiveNumber);
  app.add_option("--rows", rows, "rows stored before the track queries (default: --updates)");
  app.add_option("--batch-ms", batch_ms, "stream time per batch")->check(CLI::Range(0.1, 60000.0));
  app.add_option("--queries", queries, "track queries timed")->check(CLI::Range(1, 1'000'000));
  app.add_option("--postgres", postgres_url,
                 "also a PostgreSQL store at this URL (its tables are appended to)")
      ->envname("LANDMARC_BENCH_POSTGRES_URL");
  app.add_flag(
      "--start-postgres", start_postgres,
      "also PostgreSQL, on a throwaway server started in a temporary folder (server defaults)");
  app.add_flag("--no-fences", no_fences, "leave out the fence evaluation figures");
  app.add_option("--dir", dir, "folder for the SQLite files (default: a temporary one)");
  CLI11_PARSE(app, argc, argv);
  rows = std::max(rows, updates);

  try {
    fs::path work = dir.empty() ? fs::temp_directory_path() / fmt::format("bench-hub-{}", getpid())
                                : fs::path(dir);
    fs::create_directories(work);
    for (const char* f : {"raw.db", "store.db"}) {
      for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(work / (std::string(f) + suffix));
    }
    std::cout << fmt::format(
        "warehouse stream: {} tags, one update each per {} s ({:.0f} updates/s)\n", tags, kPeriodS,
        tags / kPeriodS);
    if (!no_fences) fence_figures(tags, batch_ms, std::min<std::uint64_t>(updates, 1'000'000));
    // Raw SQLite before and after the store (the machine's load varies),
    // one row and 64 rows per INSERT; the ratios use the best of each form
    // (the plain loop) and of all four (the fastest form, the hardest anchor).
    RawRates raw;
    auto raw_run = [&](const char* when) {
      for (int per_statement : {1, 64}) {
        for (const char* suffix : {"", "-wal", "-shm"})
          fs::remove(work / (std::string("raw.db") + suffix));
        const Rate r = raw_sqlite_rate(work / "raw.db", tags, batch_ms, updates, per_statement);
        std::cout << fmt::format(
            "{:<11} {:>10.0f} rows/s {}, {} row(s) per INSERT; per CPU second {:.0f}/s (the same "
            "records with text tag ids, a prepared INSERT stepped in a loop into a table without "
            "index or key, all in one transaction; 4 KiB pages, WAL, synchronous=NORMAL, 64 MiB "
            "cache, checkpoints as the store)\n",
            "raw SQLite", r.wall, when, per_statement, r.cpu);
        for (Rate* best : {per_statement == 1 ? &raw.plain : &raw.fastest, &raw.fastest})
          *best = {std::max(best->wall, r.wall), std::max(best->cpu, r.cpu)};
      }
    };
    raw_run("(before the store)");

    const fs::path store_path = work / "store.db";
    {
      auto store = landmarc::hub::open_history_store("sqlite:" + store_path.string());
      const auto f = measure(*store, tags, batch_ms, updates, rows, queries, [&] {
        store->apply_retention({}, 0);  // checkpoints the log into the file
        return sqlite_file_bytes(store_path);
      });
      raw_run("(after the store)");
      print("SQLite", f, raw, true);
    }
    std::cout << fmt::format("SQLite      page size {} B (raw runs: 4096 B)\n",
                             sqlite_page_size(store_path));
    std::unique_ptr<landmarc::testing::PgServer> server;
    if (start_postgres) {
      server = std::make_unique<landmarc::testing::PgServer>(/*fsync=*/true);
      postgres_url = server->url();
    }
    if (!postgres_url.empty()) {
      auto store = landmarc::hub::open_history_store(postgres_url);
      const int server_pid = server ? server->postmaster_pid() : 0;
      const auto f = measure(
          *store, tags, batch_ms, updates, rows, queries, [&] { return store->size_bytes(); },
          [&] { return process_tree_cpu_s(server_pid); });
      print("PostgreSQL", f, raw, false, server_pid > 0);
    }
    if (dir.empty()) fs::remove_all(work);
  } catch (const std::exception& e) {
    std::cerr << "bench_hub_store: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
