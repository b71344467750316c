#include "landmarc/huge_pages.hpp"

#include <malloc.h>
#include <sys/mman.h>
#include <unistd.h>

#include <cstdint>
#include <cstdlib>

namespace landmarc {

void advise_huge_pages(const void* data, std::size_t bytes) {
  constexpr std::uintptr_t kHuge = std::uintptr_t{2} << 20;
  const auto begin = reinterpret_cast<std::uintptr_t>(data);
  const std::uintptr_t first = (begin + kHuge - 1) & ~(kHuge - 1);
  const std::uintptr_t last = (begin + bytes) & ~(kHuge - 1);
  if (data == nullptr || last <= first) return;
#ifdef MADV_HUGEPAGE
  // Failure (no THP in this kernel, memory not from mmap) leaves small pages.
  (void)::madvise(reinterpret_cast<void*>(first), last - first, MADV_HUGEPAGE);
#endif
}

bool advise_huge_pages_for_heap(std::size_t bytes) {
  void* const before = ::sbrk(0);
  if (before == reinterpret_cast<void*>(-1)) return false;
  // The next growth of the main heap takes `bytes` more than it needs, and
  // freeing never gives that back (a trim would return the 2 MiB pages).
  if (::mallopt(M_TOP_PAD, static_cast<int>(bytes)) == 0) return false;
  (void)::mallopt(M_TRIM_THRESHOLD, static_cast<int>(2 * bytes));
  // Blocks under the mmap threshold come from the heap: take them until it
  // has grown, then give them back to the (now large) top.
  constexpr std::size_t kStep = 64 << 10;
  void* blocks[64];
  int taken = 0;
  while (taken < 64 && ::sbrk(0) == before)
    if ((blocks[taken] = std::malloc(kStep)) != nullptr)
      ++taken;
    else
      break;
  void* const after = ::sbrk(0);
  for (int i = 0; i < taken; ++i) std::free(blocks[i]);
  if (after == before || after == reinterpret_cast<void*>(-1)) return false;
  advise_huge_pages(
      before, static_cast<std::size_t>(static_cast<char*>(after) - static_cast<char*>(before)));
  return true;
}

}  // namespace landmarc
