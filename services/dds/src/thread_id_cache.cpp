// A per-thread cache for syscall(SYS_gettid).
//
// Debian builds Fast DDS 2.9 with its assertions, and each operation on a
// reliable reader's WriterProxy asserts that the calling thread holds the
// proxy's mutex: a gettid system call per check, several per received
// sample. In a virtual machine a system call costs about a microsecond, and
// on the warehouse these were 55-65 % of the CPU time of the monitor, the
// hub and `landmarc up` (perf: __x64_sys_gettid under
// WriterProxy::get_thread_id). A thread's id never changes, so this
// definition of syscall(), which the dynamic linker binds before libc's for
// every library of the process, answers SYS_gettid from a per-thread cache
// (cleared in a forked child) and hands every other call to libc's.
//
// Not under the sanitizers, whose runtimes want to see the real calls.

#include "landmarc/dds/thread_id_cache.hpp"

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define LANDMARC_NO_TID_CACHE 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer) || \
    __has_feature(memory_sanitizer)
#define LANDMARC_NO_TID_CACHE 1
#endif
#endif

#ifndef LANDMARC_NO_TID_CACHE

#include <dlfcn.h>
#include <pthread.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <cstdarg>

namespace {

using SyscallFn = long (*)(long, ...);

std::atomic<SyscallFn> libc_syscall{nullptr};
thread_local long cached_tid = 0;
thread_local unsigned long cached_answers = 0;

void forget_tid() { cached_tid = 0; }

// libc's syscall(), resolved on first use: the libraries' own constructors
// run before this file's and may already make calls.
SyscallFn next_syscall() {
  SyscallFn f = libc_syscall.load(std::memory_order_acquire);
  if (f == nullptr) {
    const int saved_errno = errno;
    f = reinterpret_cast<SyscallFn>(dlsym(RTLD_NEXT, "syscall"));
    errno = saved_errno;
    libc_syscall.store(f, std::memory_order_release);
  }
  return f;
}

// The fork handler runs in a forked child's only thread.
__attribute__((constructor)) void install_fork_handler() {
  next_syscall();
  pthread_atfork(nullptr, nullptr, forget_tid);
}

bool creates_process(long number) {
  switch (number) {
#ifdef SYS_fork
    case SYS_fork:
#endif
#ifdef SYS_vfork
    case SYS_vfork:
#endif
#ifdef SYS_clone3
    case SYS_clone3:
#endif
    case SYS_clone:
      return true;
    default:
      return false;
  }
}

}  // namespace

extern "C" long syscall(long number, ...) noexcept {
  if (number == SYS_gettid) {
    if (cached_tid == 0) cached_tid = ::gettid();
    ++cached_answers;
    return cached_tid;
  }
  const SyscallFn next = next_syscall();
  if (next == nullptr) {  // a static link: no libc syscall() to hand on to
    errno = ENOSYS;
    return -1;
  }
  // Six arguments whatever the call takes, as libc's own syscall() passes
  // six registers: the ABI's save area holds them all.
  va_list ap;
  va_start(ap, number);
  long a[6];
  for (auto& x : a) x = va_arg(ap, long);
  va_end(ap);
  const long result = next(number, a[0], a[1], a[2], a[3], a[4], a[5]);
  // A child made by a raw fork or clone runs no fork handler.
  if (result == 0 && creates_process(number)) cached_tid = 0;
  return result;
}

namespace landmarc::dds {
bool thread_id_cache_active() { return next_syscall() != nullptr; }
unsigned long thread_id_cache_answers() { return cached_answers; }
}  // namespace landmarc::dds

#else

namespace landmarc::dds {
bool thread_id_cache_active() { return false; }
unsigned long thread_id_cache_answers() { return 0; }
}  // namespace landmarc::dds

#endif
