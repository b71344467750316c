// syscall(SYS_gettid) from the DDS wrapper's per-thread cache: each thread
// gets its own id, the kernel's; a forked child gets its own; every other
// call still reaches the kernel with its arguments and errno.

#include <dlfcn.h>
#include <gtest/gtest.h>
#include <sys/syscall.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <thread>

#include "landmarc/dds/thread_id_cache.hpp"

namespace {

TEST(ThreadIdCache, EachThreadAndAForkedChildGetTheirOwnId) {
  const unsigned long before = landmarc::dds::thread_id_cache_answers();
  const long main_id = syscall(SYS_gettid);
  EXPECT_EQ(main_id, static_cast<long>(gettid()));  // glibc's gettid() is the kernel's own
  EXPECT_EQ(syscall(SYS_gettid), main_id);
  long other_id = 0, other_again = 0;
  pid_t other_kernel = 0;
  unsigned long other_answers = 0;
  std::thread t([&] {
    other_id = syscall(SYS_gettid);
    other_again = syscall(SYS_gettid);
    other_kernel = gettid();
    other_answers = landmarc::dds::thread_id_cache_answers();
  });
  t.join();
  EXPECT_EQ(other_id, static_cast<long>(other_kernel));
  EXPECT_EQ(other_again, other_id);
  EXPECT_NE(other_id, main_id);
  // Sanitizer builds keep libc's syscall(): the same answers, none cached.
  if (landmarc::dds::thread_id_cache_active()) {
    EXPECT_EQ(landmarc::dds::thread_id_cache_answers() - before, 2u);
    EXPECT_EQ(other_answers, 2u);
    // What a shared library's call binds to (Fast DDS's, through its PLT):
    // the process's global syscall, which must be this cache.
    const auto global = reinterpret_cast<long (*)(long, ...)>(dlsym(RTLD_DEFAULT, "syscall"));
    ASSERT_NE(global, nullptr);
    const unsigned long mark = landmarc::dds::thread_id_cache_answers();
    EXPECT_EQ(global(SYS_gettid), main_id);
    EXPECT_EQ(landmarc::dds::thread_id_cache_answers(), mark + 1);
  } else {
    EXPECT_EQ(landmarc::dds::thread_id_cache_answers(), 0u);
  }

  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) _exit(syscall(SYS_gettid) == static_cast<long>(getpid()) ? 0 : 1);
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  EXPECT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << "the child saw its parent's id";
  EXPECT_EQ(syscall(SYS_gettid), main_id);
}

TEST(ThreadIdCache, OtherCallsReachTheKernelWithTheirArgumentsAndErrno) {
  EXPECT_EQ(syscall(SYS_getpid), static_cast<long>(getpid()));
  char buffer[4] = {};
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  EXPECT_EQ(syscall(SYS_write, fds[1], "abc", 3), 3);
  EXPECT_EQ(syscall(SYS_read, fds[0], buffer, 3), 3);
  EXPECT_STREQ(buffer, "abc");
  close(fds[0]);
  close(fds[1]);
  errno = 0;
  EXPECT_EQ(syscall(SYS_close, -1), -1);
  EXPECT_EQ(errno, EBADF);
}

}  // namespace
