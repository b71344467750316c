// The SQLite history store: answers, duplicates, persistence, retention,
// and a read-only or full database (clear error, nothing damaged), on real
// file systems mounted for the test (root, as in CI).

#include <gtest/gtest.h>
#include <sqlite3.h>
#include <sys/mount.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>
#include <csignal>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <string>

#include "hub_stream.hpp"
#include "landmarc/hub/history_store.hpp"

namespace landmarc::hub {
namespace {

namespace fs = std::filesystem;
using testing::make_stream;

class TempDir {
 public:
  TempDir() {
    std::string tmpl = (fs::temp_directory_path() / "hubstore-XXXXXX").string();
    if (!mkdtemp(tmpl.data())) throw std::runtime_error("mkdtemp failed");
    path_ = tmpl;
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path_, ec);
  }
  std::string file(const std::string& name) const { return (path_ / name).string(); }
  const fs::path& path() const { return path_; }

 private:
  fs::path path_;
};

// PRAGMA integrity_check through a connection of its own.
std::string integrity(const std::string& path) {
  sqlite3* db = nullptr;
  std::string result = "cannot open";
  if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) == SQLITE_OK) {
    sqlite3_stmt* s = nullptr;
    if (sqlite3_prepare_v2(db, "PRAGMA integrity_check", -1, &s, nullptr) == SQLITE_OK &&
        sqlite3_step(s) == SQLITE_ROW) {
      result = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
    }
    sqlite3_finalize(s);
  }
  sqlite3_close(db);
  return result;
}

std::string pragma_text(const std::string& path, const char* sql) {
  sqlite3* db = nullptr;
  std::string result;
  sqlite3_open(path.c_str(), &db);
  sqlite3_stmt* s = nullptr;
  if (sqlite3_prepare_v2(db, sql, -1, &s, nullptr) == SQLITE_OK && sqlite3_step(s) == SQLITE_ROW) {
    result = reinterpret_cast<const char*>(sqlite3_column_text(s, 0));
  }
  sqlite3_finalize(s);
  sqlite3_close(db);
  return result;
}

void append_in_batches(HistoryStore& store, const std::vector<LocationRecord>& stream,
                       std::size_t batch) {
  for (std::size_t i = 0; i < stream.size(); i += batch) {
    const std::size_t n = std::min(batch, stream.size() - i);
    store.append_locations(std::span(stream).subspan(i, n));
  }
}

std::vector<FenceEventRecord> some_events(const std::vector<LocationRecord>& stream) {
  std::vector<FenceEventRecord> ev;
  for (std::size_t i = 0; i < stream.size(); i += 37) {
    const auto& r = stream[i];
    ev.push_back({i % 2 ? "zone-b" : "zone-a", r.tag_id,
                  i % 3 ? FenceEventRecord::Kind::Entry : FenceEventRecord::Kind::Exit, r.event_ns,
                  r.x, r.y, r.z});
  }
  return ev;
}

TEST(SqliteHistoryStore, AnswersTrackAtInstantAndEventsExactly) {
  TempDir dir;
  auto store = open_history_store("sqlite:" + dir.file("h.db"));
  EXPECT_EQ(store->kind(), "sqlite");
  const auto stream = make_stream(40, 1.0, 120.0);
  append_in_batches(*store, stream, 333);
  const auto events = some_events(stream);
  store->append_events(events);

  const std::int64_t t0 = stream.front().event_ns;
  for (const std::string tag : {"tag-000000", "tag-000017", "tag-000039"}) {
    const auto want =
        testing::expected_track(stream, tag, t0 + 10'000'000'000, t0 + 50'000'000'000, 1000);
    const auto got = store->track(tag, t0 + 10'000'000'000, t0 + 50'000'000'000, 1000);
    ASSERT_EQ(got.size(), want.size()) << tag;
    ASSERT_FALSE(got.empty());
    for (std::size_t i = 0; i < got.size(); ++i)
      EXPECT_TRUE(testing::same_location(got[i], want[i]));
  }
  EXPECT_EQ(store->track("tag-000001", t0, t0 + 100'000'000'000, 5).size(), 5u);
  EXPECT_TRUE(store->track("nobody", t0, t0 + 100'000'000'000, 5).empty());

  const std::int64_t at = t0 + 60'500'000'000;
  const auto want_now = testing::expected_at_instant(stream, at, 2'000'000'000);
  const auto got_now = store->at_instant(at, 2'000'000'000);
  ASSERT_EQ(got_now.size(), 40u);
  ASSERT_EQ(got_now.size(), want_now.size());
  for (std::size_t i = 0; i < got_now.size(); ++i) {
    EXPECT_TRUE(testing::same_location(got_now[i], want_now[i])) << i;
  }
  EXPECT_TRUE(store->at_instant(t0 - 1, 1'000'000'000).empty());

  const auto all = store->events("", INT64_MIN, INT64_MAX, 1'000'000);
  ASSERT_EQ(all.size(), events.size());
  for (std::size_t i = 0; i < all.size(); ++i) EXPECT_TRUE(testing::same_event(all[i], events[i]));
  const auto zone_a = store->events("zone-a", t0, t0 + 30'000'000'000, 1000);
  std::size_t want_a = 0;
  for (const auto& e : events) want_a += e.zone_id == "zone-a" && e.event_ns <= t0 + 30'000'000'000;
  EXPECT_EQ(zone_a.size(), want_a);
  for (const auto& e : zone_a) EXPECT_EQ(e.zone_id, "zone-a");
}

TEST(SqliteHistoryStore, RepeatsAreStoredOnceAndUnstorableRecordsSkipped) {
  TempDir dir;
  auto store = open_history_store(dir.file("h.db"));
  auto stream = make_stream(5, 1.0, 10.0);
  EXPECT_EQ(store->append_locations(stream), stream.size());
  EXPECT_EQ(store->append_locations(stream), 0u);  // a re-sent batch
  std::vector<LocationRecord> batch = {stream[0], stream[0], stream[1]};
  batch[0].event_ns += 1;
  batch[1].event_ns += 1;
  batch[1].x = 999;  // same key as batch[0]: the first one wins
  batch[2].tag_id = "fresh";
  batch[2].x = NAN;  // not storable
  LocationRecord unknown_accuracy = stream[2];
  unknown_accuracy.tag_id = "fresh";
  unknown_accuracy.accuracy_m = INFINITY;
  batch.push_back(unknown_accuracy);
  EXPECT_EQ(store->append_locations(batch), 2u);
  const auto t = store->track(stream[0].tag_id, stream[0].event_ns + 1, stream[0].event_ns + 1, 10);
  ASSERT_EQ(t.size(), 1u);
  EXPECT_EQ(t[0].x, stream[0].x);
  const auto fresh = store->track("fresh", INT64_MIN, INT64_MAX, 10);
  ASSERT_EQ(fresh.size(), 1u);
  EXPECT_EQ(fresh[0].accuracy_m, -1.0);
}

// Two stores on one file take turns (rows waiting in recent_batches, new
// tags numbered by either): each sees every row the other stored, once, and
// a repeat stored by the other is not stored again.
TEST(SqliteHistoryStore, TwoConnectionsOnOneFileSeeEachOthersRows) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  auto a = open_history_store(path);
  auto b = open_history_store(path);
  const auto stream = make_stream(40, 0.5, 30.0, 5);  // 2,400 rows, 15 slots
  std::size_t stored = 0;
  for (std::size_t i = 0, turn = 0; i < stream.size(); i += 150, ++turn) {
    const auto part = std::span(stream).subspan(i, std::min<std::size_t>(150, stream.size() - i));
    stored += (turn % 2 ? *b : *a).append_locations(part);
    // The other one repeats part of it: nothing new.
    EXPECT_EQ((turn % 2 ? *a : *b).append_locations(part.subspan(0, 20)), 0u) << turn;
  }
  EXPECT_EQ(stored, stream.size());
  for (HistoryStore* store : {a.get(), b.get()}) {
    for (int t : {0, 17, 39}) {
      const auto got = store->track(testing::tag_name(t), INT64_MIN, INT64_MAX, 100000);
      const auto want =
          testing::expected_track(stream, testing::tag_name(t), INT64_MIN, INT64_MAX, 100000);
      ASSERT_EQ(got.size(), want.size()) << t;
      for (std::size_t k = 0; k < got.size(); ++k)
        EXPECT_TRUE(testing::same_location(got[k], want[k])) << t << " " << k;
    }
    const std::int64_t at = stream[stream.size() / 2].event_ns;
    EXPECT_EQ(store->at_instant(at, INT64_MAX).size(),
              testing::expected_at_instant(stream, at, INT64_MAX).size());
  }
}

TEST(SqliteHistoryStore, SurvivesReopeningInWalModeWithZones) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  const auto stream = make_stream(10, 1.0, 20.0);
  Zone z;
  z.id = "dock";
  z.name = "Dock \"A\"";
  z.polygon = {{0, 0}, {4, 0}, {4, 3}};
  z.z_min = 0;
  z.floor = 2;
  z.tolerance_m = 0.25;
  z.exit_delay_s = 3;
  z.revision = 4;
  Zone c;
  c.id = "circle";
  c.shape = Zone::Shape::Circle;
  c.center = {1.5, -2.25};
  c.radius_m = 7;
  {
    auto store = open_history_store(path);
    store->append_locations(stream);
    store->put_zone(z);
    store->put_zone(c);
    z.revision = 5;
    z.name = "Dock A";
    store->put_zone(z);  // replaces
    Zone gone = c;
    gone.id = "gone";
    store->put_zone(gone);
    EXPECT_TRUE(store->delete_zone("gone"));
    EXPECT_FALSE(store->delete_zone("gone"));
  }
  EXPECT_EQ(pragma_text(path, "PRAGMA journal_mode"), "wal");
  EXPECT_EQ(pragma_text(path, "PRAGMA auto_vacuum"), "2");  // incremental
  auto store = open_history_store("sqlite:" + path);
  EXPECT_EQ(store->track("tag-000003", INT64_MIN, INT64_MAX, 1000).size(), 20u);
  const auto zones = store->zones();
  ASSERT_EQ(zones.size(), 2u);
  EXPECT_EQ(zones[0].id, "circle");
  EXPECT_EQ(zones[0].shape, Zone::Shape::Circle);
  EXPECT_EQ(zones[0].center.y, -2.25);
  EXPECT_EQ(zones[0].radius_m, 7);
  EXPECT_EQ(zones[1].id, "dock");
  EXPECT_EQ(zones[1].name, "Dock A");
  EXPECT_EQ(zones[1].revision, 5);
  ASSERT_EQ(zones[1].polygon.size(), 3u);
  EXPECT_EQ(zones[1].polygon[2].y, 3);
  EXPECT_EQ(zones[1].z_min, 0.0);
  EXPECT_FALSE(zones[1].z_max.has_value());
  EXPECT_EQ(zones[1].floor, 2);
  EXPECT_EQ(zones[1].exit_delay_s, 3);
  EXPECT_EQ(zones[1].tolerance_m, 0.25);
}

TEST(SqliteHistoryStore, RetentionByAgeDropsOlderRowsOnly) {
  TempDir dir;
  auto store = open_history_store(dir.file("h.db"));
  const auto stream = make_stream(20, 1.0, 100.0);
  append_in_batches(*store, stream, 500);
  store->append_events(some_events(stream));
  const std::int64_t now = stream.back().event_ns;
  const std::int64_t cutoff = now - 30'000'000'000;
  std::uint64_t want = 0;
  for (const auto& r : stream) want += r.event_ns < cutoff;
  for (const auto& e : some_events(stream)) want += e.event_ns < cutoff;
  EXPECT_EQ(store->apply_retention({30.0, 0}, now), want);
  for (const auto& r : store->track("tag-000004", INT64_MIN, INT64_MAX, 100000)) {
    EXPECT_GE(r.event_ns, cutoff);
  }
  EXPECT_EQ(store->track("tag-000004", INT64_MIN, INT64_MAX, 100000).size(),
            testing::expected_track(stream, "tag-000004", cutoff, INT64_MAX, 100000).size());
  EXPECT_EQ(store->apply_retention({30.0, 0}, now), 0u);
  EXPECT_EQ(store->apply_retention({}, now), 0u);  // no rule: keeps everything
}

TEST(SqliteHistoryStore, RetentionBySizeDeletesOldestAndShrinksTheFile) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  auto store = open_history_store(path);
  const auto stream = make_stream(200, 1.0, 150.0);  // 30,000 rows
  append_in_batches(*store, stream, 2000);
  const std::uint64_t full = store->size_bytes();
  ASSERT_GT(full, 1'000'000u);
  const std::uint64_t bound = full / 3;
  EXPECT_GT(store->apply_retention({0.0, bound}, stream.back().event_ns), 0u);
  EXPECT_LE(store->size_bytes(), bound);
  EXPECT_LE(fs::file_size(path), bound + 64 * 1024);  // freed pages returned to the file system
  // The newest rows are kept, the oldest gone.
  const auto t = store->track("tag-000010", INT64_MIN, INT64_MAX, 100000);
  ASSERT_FALSE(t.empty());
  EXPECT_EQ(
      t.back().event_ns,
      testing::expected_track(stream, "tag-000010", INT64_MIN, INT64_MAX, 100000).back().event_ns);
  EXPECT_GT(t.front().event_ns, stream.front().event_ns + 60'000'000'000);
  EXPECT_EQ(integrity(path), "ok");
}

TEST(SqliteHistoryStore, TheLogIsCheckpointedAndStaysBounded) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  auto store = open_history_store(path);
  const auto stream = make_stream(1000, 1.0, 400.0);  // 400,000 rows, about 29 MB stored
  std::uintmax_t largest_log = 0;
  for (std::size_t at = 0; at < stream.size(); at += 20'000) {
    const auto end = std::min(stream.size(), at + 20'000);
    append_in_batches(
        *store,
        std::vector<LocationRecord>(stream.begin() + static_cast<std::ptrdiff_t>(at),
                                    stream.begin() + static_cast<std::ptrdiff_t>(end)),
        2000);
    std::error_code ec;
    largest_log = std::max(largest_log, fs::file_size(path + "-wal", ec));
  }
  ASSERT_GT(fs::file_size(path), 20u << 20);  // more than the log may hold
  // Checkpoints every 16 MiB of log: it never grew much past that.
  EXPECT_LE(largest_log, 24u << 20);
  EXPECT_GT(largest_log, 0u);
  // The retention pass ends with a checkpoint that empties the log.
  store->apply_retention({0.0, 0}, stream.back().event_ns);
  EXPECT_EQ(fs::file_size(path + "-wal"), 0u);
  EXPECT_EQ(store->track("tag-000010", INT64_MIN, INT64_MAX, 100000).size(), 400u);
  EXPECT_EQ(integrity(path), "ok");
}

// As root the file mode does not stop writes, so the open runs in a child
// that has dropped to an unprivileged user.
TEST(SqliteHistoryStore, ReadOnlyDatabaseGivesAClearErrorAndStaysIntact) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  const auto stream = make_stream(5, 1.0, 10.0);
  open_history_store(path)->append_locations(stream);
  ASSERT_EQ(chmod(path.c_str(), 0444), 0);
  ASSERT_EQ(chmod(dir.path().c_str(), 0755), 0);
  int pipe_fd[2];
  ASSERT_EQ(pipe(pipe_fd), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    close(pipe_fd[0]);
    if (geteuid() == 0 && (setgid(65534) != 0 || setuid(65534) != 0)) _exit(3);
    std::string msg;
    int code = 1;
    try {
      open_history_store(path)->append_locations(stream);
      msg = "opened and wrote";
    } catch (const StoreError& e) {
      msg = e.what();
      code = 0;
    }
    if (write(pipe_fd[1], msg.data(), msg.size()) < 0) code = 4;
    _exit(code);
  }
  close(pipe_fd[1]);
  std::string msg;
  char buf[512];
  for (ssize_t n; (n = read(pipe_fd[0], buf, sizeof buf)) > 0;)
    msg.append(buf, static_cast<std::size_t>(n));
  close(pipe_fd[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << msg;
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find("read-only"), std::string::npos) << msg;
  EXPECT_EQ(integrity(path), "ok");
  ASSERT_EQ(chmod(path.c_str(), 0644), 0);
  EXPECT_EQ(open_history_store(path)->track("tag-000001", INT64_MIN, INT64_MAX, 100).size(), 10u);
}

// A writer killed with SIGKILL mid-stream: every batch whose append had
// returned is there afterwards, and the file is intact.
TEST(SqliteHistoryStore, KillNineLosesNoAcknowledgedBatch) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  const auto stream = make_stream(500, 1.0, 200.0);  // 100,000 rows, 200 batches
  int acks[2];
  ASSERT_EQ(pipe(acks), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    close(acks[0]);
    auto store = open_history_store(path);
    for (std::size_t i = 0; i < stream.size(); i += 500) {
      store->append_locations(std::span(stream).subspan(i, 500));
      const std::uint32_t done = static_cast<std::uint32_t>(i / 500 + 1);
      if (write(acks[1], &done, sizeof done) != sizeof done) _exit(2);
    }
    pause();  // killed before it gets here in practice
    _exit(0);
  }
  close(acks[1]);
  std::uint32_t acked = 0, v = 0;
  while (acked < 60 && read(acks[0], &v, sizeof v) == sizeof v) acked = v;
  kill(pid, SIGKILL);
  // Acknowledgements already in the pipe count too: they were sent after
  // their batch was stored.
  while (read(acks[0], &v, sizeof v) == sizeof v) acked = v;
  close(acks[0]);
  int status = 0;
  waitpid(pid, &status, 0);
  ASSERT_TRUE(WIFSIGNALED(status) || acked == 200) << "the writer ended on its own: " << status;
  ASSERT_GE(acked, 60u);
  EXPECT_EQ(integrity(path), "ok");  // recovers from the log left behind
  auto store = open_history_store(path);
  std::size_t rows = 0;
  for (int t = 0; t < 500; ++t) {
    rows += store->track(testing::tag_name(t), INT64_MIN, INT64_MAX, 100000).size();
  }
  EXPECT_GE(rows, std::size_t{acked} * 500);
  EXPECT_LE(rows, std::size_t{acked + 1} * 500);  // at most the batch in flight besides
  EXPECT_EQ(rows % 500, 0u);                      // never part of a batch
}

// Fills a store until an append fails; checks the error, that the failed
// batch left nothing behind and everything before it is intact, and that
// appends work again once make_room() has made room.
template <typename MakeRoom>
void fill_until_full(const std::string& url, const std::string& path, MakeRoom make_room) {
  auto store = open_history_store(url);
  const auto stream = make_stream(1000, 1.0, 400.0);
  std::size_t stored = 0;
  std::string error;
  for (std::size_t i = 0; i < stream.size(); i += 1000) {
    try {
      stored += store->append_locations(std::span(stream).subspan(i, 1000));
    } catch (const StoreError& e) {
      error = e.what();
      break;
    }
  }
  ASSERT_FALSE(error.empty()) << "the store never filled up";
  EXPECT_NE(error.find(path), std::string::npos) << error;
  EXPECT_NE(error.find("full"), std::string::npos) << error;
  EXPECT_NE(error.find("no space left"), std::string::npos) << error;
  ASSERT_GT(stored, 0u);
  // Exactly the acknowledged batches are there, and queries still work.
  std::size_t rows = 0;
  for (int t = 0; t < 1000; ++t)
    rows += store->track(testing::tag_name(t), INT64_MIN, INT64_MAX, 100000).size();
  EXPECT_EQ(rows, stored);
  make_room(*store);
  EXPECT_GT(store->append_locations(std::span(stream).subspan(stored, 500)), 0u);
  store.reset();
  EXPECT_EQ(integrity(path), "ok");
}

TEST(SqliteHistoryStore, FullDatabaseGivesAClearErrorAndNoDamage) {
  TempDir dir;
  const std::string path = dir.file("h.db");
  // Retention makes room under the cap.
  fill_until_full("sqlite:" + path + "?max_size_mb=2", path, [](HistoryStore& store) {
    EXPECT_GT(store.apply_retention({0.0, store.size_bytes() / 2}, 0), 0u);
  });
}

// Mounts a file system for a test and unmounts it however the test ends
// (before TempDir removes the folder). Mounting needs root, as CI runs:
// elsewhere the test fails and says so rather than passing without testing.
class Mount {
 public:
  Mount(const std::string& source, const std::string& dir, const char* type, unsigned long flags,
        const char* data)
      : dir_(dir) {
    fs::create_directories(dir);
    ok_ = mount(source.c_str(), dir.c_str(), type, flags, data) == 0;
    if (!ok_) error_ = std::strerror(errno);
  }
  ~Mount() {
    if (ok_) umount2(dir_.c_str(), MNT_DETACH);
  }
  bool ok() const { return ok_; }
  std::string why() const {
    return "cannot mount at " + dir_ + " (" + error_ +
           "); this test needs root (CI runs as root) and is not skipped";
  }

 private:
  std::string dir_, error_;
  bool ok_ = false;
};

// A real full file system: a 2 MiB tmpfs.
TEST(SqliteHistoryStore, FullDiskGivesAClearErrorAndNoDamage) {
  TempDir dir;
  const std::string mnt = dir.file("small");
  Mount small("tmpfs", mnt, "tmpfs", 0, "size=2m");
  ASSERT_TRUE(small.ok()) << small.why();
  const std::string path = mnt + "/h.db";
  // Deleting needs log space too, so here room comes from a larger disk.
  fill_until_full(path, path, [&](HistoryStore&) {
    ASSERT_EQ(mount("tmpfs", mnt.c_str(), "tmpfs", MS_REMOUNT, "size=8m"), 0)
        << std::strerror(errno);
  });
}

// A history on a file system mounted read-only (root ignores file modes, a
// read-only mount it does not): the store refuses to open, naming the file;
// the file is untouched and everything stored before is there.
TEST(SqliteHistoryStore, ReadOnlyMountGivesAClearErrorAndNoDamage) {
  TempDir dir;
  const std::string data = dir.file("data"), ro = dir.file("ro");
  fs::create_directories(data);
  const std::string path = data + "/h.db";
  const auto stream = make_stream(50, 1.0, 30.0);
  std::size_t stored = 0;
  {
    auto store = open_history_store(path);
    for (std::size_t i = 0; i < stream.size(); i += 250)
      stored += store->append_locations(std::span(stream).subspan(i, 250));
  }
  ASSERT_EQ(stored, stream.size());
  Mount bind(data, ro, nullptr, MS_BIND, nullptr);
  ASSERT_TRUE(bind.ok()) << bind.why();
  ASSERT_EQ(mount(nullptr, ro.c_str(), nullptr, MS_REMOUNT | MS_BIND | MS_RDONLY, nullptr), 0)
      << std::strerror(errno);
  const std::string ro_path = ro + "/h.db";
  try {
    open_history_store(ro_path)->append_locations(stream);
    FAIL() << "opened and wrote a database on a read-only mount";
  } catch (const StoreError& e) {
    std::cerr << "refused as it should be: " << e.what() << "\n";
    EXPECT_NE(std::string(e.what()).find(ro_path), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("read-only"), std::string::npos) << e.what();
  }
  EXPECT_EQ(integrity(path), "ok");
  auto store = open_history_store(path);
  std::size_t rows = 0;
  for (int t = 0; t < 50; ++t)
    rows += store->track(testing::tag_name(t), INT64_MIN, INT64_MAX, 100000).size();
  EXPECT_EQ(rows, stored);
}

TEST(SqliteHistoryStore, OpenErrorsNameTheDatabase) {
  try {
    open_history_store("sqlite:/nonexistent-dir/x/h.db");
    FAIL() << "opened a database in a missing folder";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("/nonexistent-dir/x/h.db"), std::string::npos) << e.what();
  }
  EXPECT_THROW(open_history_store("sqlite:"), StoreError);
  EXPECT_THROW(open_history_store("sqlite:/tmp/x.db?fast=yes"), StoreError);
  EXPECT_THROW(open_history_store("sqlite:/tmp/x.db?max_size_mb=0"), StoreError);
  TempDir dir;
  const std::string junk = dir.file("junk.db");
  std::FILE* f = std::fopen(junk.c_str(), "w");
  std::fputs("this is not a database, just some text that is long enough to matter......", f);
  std::fclose(f);
  try {
    open_history_store(junk);
    FAIL() << "opened a text file";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find(junk), std::string::npos) << e.what();
  }
}

// A history in an earlier layout (2: one SQL row per waiting update in
// recent_locations) is refused, naming the file and both layouts, and left
// as it was; a store the current hub wrote opens again.
TEST(SqliteHistoryStore, EarlierLayoutIsRefusedClearlyAndLeftAlone) {
  TempDir dir;
  const std::string old = dir.file("old.db");
  {
    sqlite3* db = nullptr;
    ASSERT_EQ(sqlite3_open(old.c_str(), &db), SQLITE_OK);
    ASSERT_EQ(sqlite3_exec(db,
                           "CREATE TABLE locations (slot INTEGER, tag INTEGER, event_ns INTEGER);"
                           "CREATE TABLE recent_locations (slot INTEGER);"
                           "INSERT INTO locations VALUES (1, 1, 2000000000);"
                           "PRAGMA user_version = 2;",
                           nullptr, nullptr, nullptr),
              SQLITE_OK);
    sqlite3_close(db);
  }
  try {
    open_history_store(old);
    FAIL() << "opened a history of layout 2";
  } catch (const StoreError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find(old), std::string::npos) << msg;
    EXPECT_NE(msg.find("layout 2"), std::string::npos) << msg;
    EXPECT_NE(msg.find("layout 3"), std::string::npos) << msg;
  }
  EXPECT_EQ(pragma_text(old, "PRAGMA user_version"), "2");
  EXPECT_EQ(pragma_text(old, "SELECT count(*) FROM locations"), "1");
  EXPECT_EQ(pragma_text(old, "SELECT count(*) FROM sqlite_schema WHERE name = 'recent_batches'"),
            "0");
  const std::string current = dir.file("current.db");
  open_history_store(current)->append_locations(make_stream(10, 1.0, 3.0));
  EXPECT_EQ(
      open_history_store(current)->track(testing::tag_name(0), INT64_MIN, INT64_MAX, 100).size(),
      3u);
}

}  // namespace
}  // namespace landmarc::hub
