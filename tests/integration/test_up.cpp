// `landmarc up`, the README's first command, as a user runs it: live
// estimates for every tracking tag of the paper testbed within a minute, a
// service killed with SIGKILL reported and restarted, estimates flowing again
// afterwards, and SIGTERM stopping everything with exit 0.

#include <dirent.h>
#include <fmt/format.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <cerrno>
#include <fstream>
#include <map>
#include <regex>
#include <thread>

#include "landmarc/site.hpp"
#include "pipeline_support.hpp"
#include "tcp_support.hpp"

namespace landmarc::test {
namespace {

namespace fs = std::filesystem;
using namespace std::chrono_literals;

// The services `landmarc up` runs right now: program name -> pid, read from
// /proc (a child's parent pid and the program it runs).
std::map<std::string, pid_t> children_of(pid_t parent) {
  std::map<std::string, pid_t> out;
  DIR* proc = ::opendir("/proc");
  if (!proc) return out;
  while (dirent* e = ::readdir(proc)) {
    char* end = nullptr;
    const long pid = std::strtol(e->d_name, &end, 10);
    if (*end != '\0' || pid <= 0) continue;
    std::ifstream stat(fmt::format("/proc/{}/stat", pid));
    std::string line;
    if (!std::getline(stat, line)) continue;
    // pid (comm) state ppid ...; comm may hold spaces, so split after ')'.
    const auto close = line.rfind(')');
    if (close == std::string::npos) continue;
    std::istringstream rest(line.substr(close + 2));
    std::string state;
    long ppid = 0;
    rest >> state >> ppid;
    if (ppid != parent || state == "Z") continue;
    std::error_code ec;
    const auto exe = fs::read_symlink(fmt::format("/proc/{}/exe", pid), ec);
    // Only our programs: a sanitizer build also starts llvm-symbolizer.
    if (!ec && exe.filename().string().starts_with("landmarc"))
      out[exe.filename().string()] = static_cast<pid_t>(pid);
  }
  ::closedir(proc);
  return out;
}

std::string read_text(const fs::path& path) {
  std::ifstream in(path);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

// The last "N estimates received" the status line printed; -1 before any.
long estimates_received(const std::string& log) {
  static const std::regex re("([0-9]+) estimates received");
  long last = -1;
  for (std::sregex_iterator it(log.begin(), log.end(), re), end; it != end; ++it)
    last = std::stol((*it)[1]);
  return last;
}

// True once the table printed a row (tag, x, y, ...) for every tag.
bool every_tag_shown(const std::string& log, const std::vector<std::string>& tags) {
  for (const auto& t : tags)
    if (!std::regex_search(log, std::regex("\n" + t + " +-?[0-9]+\\.[0-9]+ +-?[0-9]+\\.[0-9]+")))
      return false;
  return true;
}

template <typename Pred>
bool wait_for(Pred pred, std::chrono::seconds timeout) {
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (std::chrono::steady_clock::now() < deadline) {
    if (pred()) return true;
    std::this_thread::sleep_for(200ms);
  }
  return pred();
}

TEST(LandmarcUp, ShowsEveryTagRestartsKilledServicesAndStopsOnSigterm) {
  const auto dir = scratch_dir("up");
  const std::string site = std::string(LANDMARC_SITES_DIR) + "/paper-standard.json";
  std::vector<std::string> tags;
  for (const auto& t : load_site(site).tracking_tags) tags.push_back(t.id);
  ASSERT_EQ(tags.size(), 8u);

  Process up(LANDMARC_CLI,
             {"up", "--plain", "--site", site, "--domain", std::to_string(own_domain()),
              "--log-dir", (dir / "logs").string(), "--hub-db", (dir / "hub.sqlite").string()},
             dir / "up.log");
  ASSERT_TRUE(wait_for([&] { return every_tag_shown(up.log(), tags); }, 60s))
      << "no estimate for every tracking tag within a minute:\n"
      << up.log();

  auto before = children_of(up.pid());
  for (const char* s : {"landmarc-gateway", "landmarc-aggregator", "landmarc-locator",
                        "landmarc-monitor", "landmarc-hub"})
    ASSERT_TRUE(before.count(s)) << s << " is not a child of landmarc up";
  // Without port flags the dashboard is on 8080 and the hub on 8081.
  EXPECT_NE(read_text(dir / "logs" / "monitor.log").find(":8080/ (JSON API"), std::string::npos)
      << read_text(dir / "logs" / "monitor.log");
  EXPECT_NE(read_text(dir / "logs" / "hub.log").find(":8081/v2 (WebSocket"), std::string::npos)
      << read_text(dir / "logs" / "hub.log");

  // The locator first, then the aggregator; each one is reported and
  // restarted. The aggregator was on shared memory, so its successor runs
  // on UDP; the locator already was.
  ::kill(before.at("landmarc-locator"), SIGKILL);
  ASSERT_TRUE(wait_for(
      [&] { return up.log().find("restarting landmarc-locator") != std::string::npos; }, 20s))
      << up.log();
  ::kill(before.at("landmarc-aggregator"), SIGKILL);
  ASSERT_TRUE(wait_for(
      [&] {
        return up.log().find("landmarc-aggregator restarts on UDP only after a crash") !=
               std::string::npos;
      },
      20s))
      << up.log();
  std::map<std::string, pid_t> after;
  ASSERT_TRUE(wait_for(
      [&] {
        // All five running their programs (a child between fork and exec
        // still runs `landmarc`), the two killed ones as new processes.
        after = children_of(up.pid());
        auto running = [&](const char* name) { return after.count(name) == 1; };
        return after.size() == 5 && running("landmarc-gateway") && running("landmarc-monitor") &&
               running("landmarc-hub") && running("landmarc-locator") &&
               running("landmarc-aggregator") &&
               after.at("landmarc-locator") != before.at("landmarc-locator") &&
               after.at("landmarc-aggregator") != before.at("landmarc-aggregator");
      },
      30s))
      << "the killed services were not restarted:\n"
      << up.log();
  const std::string log = up.log();
  EXPECT_NE(log.find("landmarc-locator killed by signal 9"), std::string::npos) << log;
  EXPECT_NE(log.find("landmarc-aggregator killed by signal 9"), std::string::npos) << log;
  EXPECT_EQ(log.find("landmarc-locator restarts on UDP only"), std::string::npos) << log;
  EXPECT_EQ(after.at("landmarc-gateway"), before.at("landmarc-gateway"));
  EXPECT_EQ(after.at("landmarc-monitor"), before.at("landmarc-monitor"));

  // Estimates flow again: two more windows of every tag after both restarts.
  const long at_restart = estimates_received(up.log());
  EXPECT_TRUE(wait_for(
      [&] {
        return estimates_received(up.log()) >= at_restart + 2 * static_cast<long>(tags.size());
      },
      60s))
      << "estimates did not resume after the restarts:\n"
      << up.log();

  up.signal(SIGTERM);
  const auto status = up.wait(40s);
  ASSERT_TRUE(status.has_value()) << "landmarc up did not stop within 40 s of SIGTERM";
  EXPECT_EQ(*status, 0) << up.log();
  EXPECT_NE(up.log().find("all services stopped"), std::string::npos) << up.log();
  for (const auto& [name, pid] : after) {
    ASSERT_GT(pid, 0) << name;
    EXPECT_TRUE(::kill(pid, 0) == -1 && errno == ESRCH) << name << " outlived landmarc up";
  }
}

// `count` consecutive loopback ports free right now, the first one returned.
int free_port_block(int count) {
  for (int attempt = 0; attempt < 200; ++attempt) {
    const int base = 20000 + static_cast<int>((::getpid() * 7919 + attempt * 104729) % 40000);
    std::vector<int> fds;
    bool all = true;
    for (int i = 0; i < count && all; ++i) {
      const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
      sockaddr_in a{};
      a.sin_family = AF_INET;
      a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
      a.sin_port = htons(static_cast<std::uint16_t>(base + i));
      all = ::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a) == 0;
      fds.push_back(fd);
    }
    for (int fd : fds) ::close(fd);
    if (all) return base;
  }
  return -1;
}

// The response to GET `path` from 127.0.0.1:port, empty if none.
std::string http_get(int port, const std::string& path) {
  Client c(port);
  if (!c.connected()) return {};
  c.send("GET " + path + " HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n");
  std::string response;
  pollfd p{c.fd(), POLLIN, 0};
  char buf[4096];
  while (::poll(&p, 1, 2000) > 0) {
    const auto n = ::recv(c.fd(), buf, sizeof buf, 0);
    if (n <= 0) break;
    response.append(buf, static_cast<std::size_t>(n));
  }
  return response;
}

TEST(LandmarcUp, HttpPortGivesEveryServiceItsOwnPort) {
  const auto dir = scratch_dir("up-http");
  const int base = free_port_block(5);
  ASSERT_GT(base, 0);
  Process up(LANDMARC_CLI,
             {"up", "--plain", "--domain", std::to_string(own_domain()), "--log-dir",
              (dir / "logs").string(), "--http-port", std::to_string(base), "--hub-db",
              (dir / "hub.sqlite").string()},
             dir / "up.log");
  const std::vector<std::pair<std::string, int>> services{{"monitor", base},
                                                          {"gateway", base + 1},
                                                          {"aggregator", base + 2},
                                                          {"locator", base + 3},
                                                          {"hub", base + 4}};
  for (const auto& [name, port] : services)
    EXPECT_TRUE(wait_for(
        [&] {
          const auto r = http_get(port, "/metrics");
          return r.rfind("HTTP/1.1 200", 0) == 0 &&
                 r.find("service=\"" + name + "\"") != std::string::npos;
        },
        60s))
        << name << " serves no metrics on port " << port << ":\n"
        << up.log();
  EXPECT_NE(http_get(base, "/").find("<html"), std::string::npos) << "no dashboard on " << base;
  ::kill(up.pid(), SIGTERM);
  const auto status = up.wait(40s);
  ASSERT_TRUE(status.has_value()) << "landmarc up did not stop within 40 s of SIGTERM";
  EXPECT_EQ(*status, 0) << up.log();
}

// --standby-aggregator: two aggregators of one run see the same windows, and
// the locator uses each once (the other copy is counted as a duplicate and
// dropped). Faults of either are the chaos test's (test_chaos.cpp).
TEST(LandmarcUp, StandbyAggregatorWindowsAreUsedOnce) {
  const auto dir = scratch_dir("up-standby");
  const std::string site = std::string(LANDMARC_SITES_DIR) + "/paper-standard.json";
  std::vector<std::string> tags;
  for (const auto& t : load_site(site).tracking_tags) tags.push_back(t.id);
  const auto logs = dir / "logs";
  Process up(LANDMARC_CLI,
             {"up", "--plain", "--standby-aggregator", "--site", site, "--domain",
              std::to_string(own_domain()), "--log-dir", logs.string(), "--hub-db",
              (dir / "hub.sqlite").string(), "--run-for", "25"},
             dir / "up.log");
  ASSERT_TRUE(wait_for([&] { return every_tag_shown(up.log(), tags); }, 60s)) << up.log();
  const auto status = up.wait(60s);
  ASSERT_TRUE(status.has_value()) << up.log();
  EXPECT_EQ(*status, 0) << up.log();
  const auto primary = process::read_text((logs / "aggregator.log").string());
  const auto standby = process::read_text((logs / "aggregator-standby.log").string());
  const auto locator = process::read_text((logs / "locator.log").string());
  const std::regex windows("stopped: .* ([0-9]+) windows \\(([0-9]+) withheld\\)");
  std::smatch a, b, l;
  ASSERT_TRUE(std::regex_search(primary, a, windows)) << primary;
  ASSERT_TRUE(std::regex_search(standby, b, windows)) << standby;
  EXPECT_GT(std::stoul(a[1]), 2u);
  EXPECT_EQ(a[1], b[1]);  // both saw the whole stream
  ASSERT_TRUE(std::regex_search(locator, l, std::regex("([0-9]+) duplicates\\)"))) << locator;
  EXPECT_GT(std::stoul(l[1]), 0u) << locator;
}

}  // namespace
}  // namespace landmarc::test
