#pragma once
// The DDS domain of a test process.

#include <fcntl.h>
#include <sys/file.h>
#include <unistd.h>

#include <filesystem>
#include <string>
#include <system_error>

namespace landmarc::test {

// A DDS domain of this test process alone (ctest runs every test in its own
// process), away from the default domain 0. Tests run side by side, and an id
// from the pid alone can be another test's (pids 200 apart), so a domain is
// claimed by an exclusive lock on a file that the kernel releases when the
// process exits; the hub's Python tests claim theirs the same way
// (tests/support/own_domain.py).
inline int own_domain() {
  static const int domain = [] {
    const auto folder = std::filesystem::temp_directory_path() / "landmarc-test-domains";
    std::error_code ec;
    std::filesystem::create_directories(folder, ec);
    const int start = static_cast<int>(::getpid() % 200);
    for (int i = 0; i < 200; ++i) {
      const int d = 20 + (start + i) % 200;
      const auto path = folder / (std::to_string(d) + ".lock");
      const int fd = ::open(path.c_str(), O_CREAT | O_RDWR | O_CLOEXEC, 0666);
      if (fd < 0) continue;
      if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return d;  // fd kept open: the lock lasts
      ::close(fd);
    }
    return 20 + start;  // every domain taken: the pid's own
  }();
  return domain;
}

}  // namespace landmarc::test
