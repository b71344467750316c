#pragma once
// syscall(SYS_gettid) answered from a per-thread cache in every process that
// links the DDS wrapper (services/dds/src/thread_id_cache.cpp says why).

namespace landmarc::dds {

// False in sanitizer builds, which keep libc's syscall().
bool thread_id_cache_active();
// gettid calls of the calling thread answered from the cache so far.
unsigned long thread_id_cache_answers();

}  // namespace landmarc::dds
