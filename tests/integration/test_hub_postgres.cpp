// The PostgreSQL history store against a real server started for the test,
// and against the SQLite store: the same stream gives the same answers.

#include <gtest/gtest.h>

#include <filesystem>
#include <memory>

#include "hub_stream.hpp"
#include "landmarc/hub/history_store.hpp"
#include "pg_server.hpp"

namespace landmarc::hub {
namespace {

namespace fs = std::filesystem;
using testing::make_stream;

class HubPostgres : public ::testing::Test {
 protected:
  // A missing or broken server fails every test with the reason (no skip).
  static void SetUpTestSuite() {
    try {
      server_ = std::make_unique<landmarc::testing::PgServer>();
    } catch (const std::exception& e) {
      server_error_ = e.what();
    }
  }
  static void TearDownTestSuite() { server_.reset(); }

  void SetUp() override {
    ASSERT_TRUE(server_) << server_error_;
    sqlite_path_ =
        (fs::temp_directory_path() / ("hub-pg-" + std::to_string(getpid()) + ".db")).string();
    fs::remove(sqlite_path_);
    pg_ = open_history_store(server_->url());
    // Each test starts from empty tables.
    pg_->apply_retention({1e-9, 0}, INT64_MAX);
    for (const Zone& z : pg_->zones()) pg_->delete_zone(z.id);
    sqlite_ = open_history_store(sqlite_path_);
  }
  void TearDown() override {
    sqlite_.reset();
    for (const char* suffix : {"", "-wal", "-shm"}) fs::remove(sqlite_path_ + suffix);
  }

  // Both stores get the same calls.
  void append(std::span<const LocationRecord> batch) {
    EXPECT_EQ(pg_->append_locations(batch), sqlite_->append_locations(batch));
  }

  static std::unique_ptr<landmarc::testing::PgServer> server_;
  static std::string server_error_;
  std::string sqlite_path_;
  std::unique_ptr<HistoryStore> pg_, sqlite_;
};
std::unique_ptr<landmarc::testing::PgServer> HubPostgres::server_;
std::string HubPostgres::server_error_;

void expect_same(const std::vector<LocationRecord>& a, const std::vector<LocationRecord>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); ++i) {
    EXPECT_TRUE(testing::same_location(a[i], b[i]))
        << i << ": " << a[i].tag_id << " " << b[i].tag_id;
  }
}

TEST_F(HubPostgres, GivesTheSameAnswersAsSqliteOnTheSameStream) {
  EXPECT_EQ(pg_->kind(), "postgresql");
  auto stream = make_stream(60, 0.5, 90.0, 3);
  // Awkward text survives the array literals; a repeat within and across
  // batches is dropped alike.
  stream[5].tag_id = "tab\there\\back\nslash";
  stream[9].provider_id = "locator \"b\"";
  stream[11].tag_id = "{brace,\"comma\"} NULL";
  stream[13].algorithm = "NULL";
  stream[14].provider_id = "end\\";
  stream.insert(stream.begin() + 20, stream[19]);
  for (std::size_t i = 0; i < stream.size(); i += 700) {
    append(std::span(stream).subspan(i, std::min<std::size_t>(700, stream.size() - i)));
  }
  append(std::span(stream).subspan(0, 700));  // a re-sent batch

  std::vector<FenceEventRecord> events;
  for (std::size_t i = 0; i < stream.size(); i += 53) {
    events.push_back({i % 3 ? "zone-b" : "zone-a", stream[i].tag_id,
                      i % 2 ? FenceEventRecord::Kind::Entry : FenceEventRecord::Kind::Exit,
                      stream[i].event_ns, stream[i].x, stream[i].y, stream[i].z});
  }
  events.push_back(events.back());  // two events at one instant keep their order
  events.back().zone_id = "zone-c";
  pg_->append_events(events);
  sqlite_->append_events(events);

  const std::int64_t t0 = stream.front().event_ns;
  const std::int64_t s = 1'000'000'000;
  for (const std::string tag : {"tag-000000", "tag-000031", "tag-000059", stream[5].tag_id.c_str(),
                                stream[11].tag_id.c_str(), stream[14].tag_id.c_str(), "none"}) {
    for (auto [from, to, limit] : {std::tuple{INT64_MIN, INT64_MAX, std::size_t{100000}},
                                   std::tuple{t0 + 10 * s, t0 + 40 * s, std::size_t{100000}},
                                   std::tuple{t0 + 10 * s, t0 + 40 * s, std::size_t{7}}}) {
      const auto got = pg_->track(tag, from, to, limit);
      expect_same(got, sqlite_->track(tag, from, to, limit));
      if (tag != "none" && tag != stream[5].tag_id && tag != stream[11].tag_id) {
        expect_same(got, testing::expected_track(stream, tag, from, to, limit));
      }
    }
  }
  for (std::int64_t at : {t0 - s, t0 + 3 * s, t0 + 45 * s + 123, t0 + 200 * s}) {
    for (std::int64_t age : {std::int64_t{0}, s, 30 * s, INT64_MAX}) {
      const auto got = pg_->at_instant(at, age);
      expect_same(got, sqlite_->at_instant(at, age));
    }
  }
  ASSERT_EQ(pg_->at_instant(t0 + 45 * s, s).size(), 60u);
  for (const std::string zone : {"", "zone-a", "zone-b", "zone-c", "none"}) {
    const auto a = pg_->events(zone, t0 + 5 * s, t0 + 80 * s, 1000);
    const auto b = sqlite_->events(zone, t0 + 5 * s, t0 + 80 * s, 1000);
    ASSERT_EQ(a.size(), b.size()) << zone;
    for (std::size_t i = 0; i < a.size(); ++i)
      EXPECT_TRUE(testing::same_event(a[i], b[i])) << zone << i;
  }
  EXPECT_EQ(pg_->events("", INT64_MIN, INT64_MAX, 3).size(), 3u);

  // The same rows go under the same age rule.
  const std::int64_t now = stream.back().event_ns;
  EXPECT_EQ(pg_->apply_retention({40.0, 0}, now), sqlite_->apply_retention({40.0, 0}, now));
  expect_same(pg_->track("tag-000031", INT64_MIN, INT64_MAX, 100000),
              sqlite_->track("tag-000031", INT64_MIN, INT64_MAX, 100000));
}

TEST_F(HubPostgres, KeepsZonesAsSqliteDoes) {
  Zone a;
  a.id = "Zone-B";  // byte order: upper case before lower case
  a.polygon = {{0, 0}, {3, 0}, {3, 3}, {0, 3}};
  a.z_max = 2.5;
  a.revision = 1;
  Zone b;
  b.id = "aisle";
  b.shape = Zone::Shape::Circle;
  b.center = {1, 2};
  b.radius_m = 0.75;
  b.floor = -1;
  for (HistoryStore* st : {pg_.get(), sqlite_.get()}) {
    st->put_zone(b);
    st->put_zone(a);
    a.revision = 2;
    st->put_zone(a);
    a.revision = 1;
    EXPECT_FALSE(st->delete_zone("missing"));
  }
  const auto zp = pg_->zones();
  const auto zs = sqlite_->zones();
  ASSERT_EQ(zp.size(), 2u);
  ASSERT_EQ(zs.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(zp[i].id, zs[i].id);
    EXPECT_EQ(zp[i].revision, zs[i].revision);
    EXPECT_EQ(zp[i].shape, zs[i].shape);
    EXPECT_EQ(zp[i].polygon.size(), zs[i].polygon.size());
    EXPECT_EQ(zp[i].z_max, zs[i].z_max);
    EXPECT_EQ(zp[i].floor, zs[i].floor);
  }
  EXPECT_EQ(zp[0].id, "Zone-B");
  EXPECT_EQ(zp[0].revision, 2);
  // A second hub on the same database sees the same zones.
  EXPECT_EQ(open_history_store(server_->url())->zones().size(), 2u);
}

TEST_F(HubPostgres, RetentionBySizeKeepsTheNewest) {
  const auto stream = make_stream(100, 1.0, 200.0, 5);
  for (std::size_t i = 0; i < stream.size(); i += 2000) {
    pg_->append_locations(
        std::span(stream).subspan(i, std::min<std::size_t>(2000, stream.size() - i)));
  }
  const std::uint64_t size = pg_->size_bytes();
  EXPECT_GT(pg_->apply_retention({0.0, size / 2}, 0), 5000u);
  const auto t = pg_->track("tag-000042", INT64_MIN, INT64_MAX, 100000);
  ASSERT_FALSE(t.empty());
  EXPECT_LT(t.size(), 200u * 2 / 3);
  EXPECT_EQ(
      t.back().event_ns,
      testing::expected_track(stream, "tag-000042", INT64_MIN, INT64_MAX, 100000).back().event_ns);
}

TEST_F(HubPostgres, LostServerGivesAClearErrorAndTheNextCallReconnects) {
  const auto stream = make_stream(10, 1.0, 20.0, 9);
  pg_->append_locations(std::span(stream).subspan(0, 100));
  server_->stop(/*immediate=*/true);
  try {
    pg_->append_locations(std::span(stream).subspan(100, 100));
    FAIL() << "appended with the server down";
  } catch (const StoreError& e) {
    EXPECT_NE(std::string(e.what()).find("postgresql"), std::string::npos) << e.what();
  }
  server_->start();
  std::size_t stored = 0;
  for (int attempt = 0; attempt < 2 && stored == 0;
       ++attempt) {  // the first may see the dead socket
    try {
      stored = pg_->append_locations(std::span(stream).subspan(100, 100));
    } catch (const StoreError&) {
    }
  }
  EXPECT_EQ(stored, 100u);
  EXPECT_EQ(pg_->track("tag-000003", INT64_MIN, INT64_MAX, 100).size(), 20u);
}

TEST(HubPostgresErrors, ConnectFailureNamesTheServerWithoutThePassword) {
  try {
    open_history_store(
        "postgresql://hub:s3cret@/postgres?host=/nonexistent-socket-dir&connect_timeout=2");
    FAIL() << "connected to nothing";
  } catch (const StoreError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("cannot connect"), std::string::npos) << msg;
    EXPECT_NE(msg.find("nonexistent-socket-dir"), std::string::npos) << msg;
    EXPECT_EQ(msg.find("s3cret"), std::string::npos) << msg;
  }
}

}  // namespace
}  // namespace landmarc::hub
