#pragma once
// A throwaway PostgreSQL server from Debian's packages: initdb in a
// temporary folder, listening on a unix socket in that folder only (no TCP
// port to collide with), run as the unprivileged "postgres" user (or
// "nobody") when the caller is root, removed on destruction.

#include <pwd.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <string>

namespace landmarc::testing {

class PgServer {
 public:
  // fsync=false makes a test quick (commits still survive a server crash,
  // not an OS crash); benchmarks keep the server's defaults.
  explicit PgServer(bool fsync = false) {
    bin_ = find_bin_dir();
    std::string tmpl = (std::filesystem::temp_directory_path() / "landmarc-pg-XXXXXX").string();
    if (!mkdtemp(tmpl.data())) throw std::runtime_error("PgServer: mkdtemp failed");
    dir_ = tmpl;
    if (geteuid() == 0) {
      const passwd* pw = getpwnam("postgres");
      if (!pw) pw = getpwnam("nobody");
      if (!pw)
        throw std::runtime_error("PgServer: running as root and no 'postgres' or 'nobody' user");
      user_ = pw->pw_name;
      if (chown(dir_.c_str(), pw->pw_uid, pw->pw_gid) != 0) {
        throw std::runtime_error("PgServer: cannot hand " + dir_.string() + " to " + user_);
      }
    }
    run(bin_ + "/initdb -D " + data() +
            " -U landmarc --auth=trust --no-sync --encoding=UTF8 --locale=C",
        "initdb");
    std::ofstream conf(data() + "/postgresql.conf", std::ios::app);
    conf << "listen_addresses = ''\nunix_socket_directories = '" << dir_.string() << "'\n"
         << "port = 5432\nmax_connections = 20\nshared_buffers = 128MB\n"
         << (fsync ? "" : "fsync = off\n");
    conf.close();
    start();
  }

  ~PgServer() {
    stop();
    std::error_code ec;
    std::filesystem::remove_all(dir_, ec);
  }

  PgServer(const PgServer&) = delete;
  PgServer& operator=(const PgServer&) = delete;

  // A libpq URL for the server's "postgres" database.
  std::string url() const {
    return "postgresql:///postgres?host=" + dir_.string() + "&port=5432&user=landmarc";
  }

  // The server's main process (its first line of postmaster.pid), 0 if not running.
  int postmaster_pid() const {
    std::ifstream in(data() + "/postmaster.pid");
    int pid = 0;
    in >> pid;
    return pid;
  }

  void start() {
    run(bin_ + "/pg_ctl -w -t 60 -D " + data() + " -l " + log() + " start", "pg_ctl start");
  }
  // Immediate stop: as if the server had crashed.
  void stop(bool immediate = false) {
    const std::string cmd =
        bin_ + "/pg_ctl -w -D " + data() + " -m " + (immediate ? "immediate" : "fast") + " stop";
    std::system(as_user(cmd + " >/dev/null 2>&1").c_str());
  }

 private:
  static std::string find_bin_dir() {
    std::string best;
    std::error_code ec;
    for (const auto& e : std::filesystem::directory_iterator("/usr/lib/postgresql", ec)) {
      const auto bin = e.path() / "bin";
      if (std::filesystem::exists(bin / "initdb") && std::filesystem::exists(bin / "pg_ctl") &&
          bin.string() > best) {
        best = bin.string();
      }
    }
    if (best.empty()) {
      throw std::runtime_error(
          "PostgreSQL server programs (initdb, pg_ctl) not found under /usr/lib/postgresql/*/bin: "
          "install Debian's 'postgresql' package (deploy/install-deps.sh does)");
    }
    return best;
  }

  std::string data() const { return (dir_ / "data").string(); }
  std::string log() const { return (dir_ / "server.log").string(); }

  std::string as_user(const std::string& cmd) const {
    return user_.empty() ? cmd : "runuser -u " + user_ + " -- " + cmd;
  }

  void run(const std::string& cmd, const char* what) const {
    const std::string out = (dir_ / "cmd.out").string();
    const std::string full = "cd / && " + as_user(cmd) + " >" + out + " 2>&1";
    if (std::system(full.c_str()) != 0) {
      std::ifstream in(out), server_log(log());
      std::stringstream text;
      text << in.rdbuf() << server_log.rdbuf();
      throw std::runtime_error(std::string("PgServer: ") + what + " failed: " + cmd + "\n" +
                               text.str());
    }
  }

  std::string bin_;
  std::filesystem::path dir_;
  std::string user_;
};

}  // namespace landmarc::testing
