#pragma once
// Large arrays written once from start to end (the rows of a readings file,
// a window's signal vectors) take one page fault per 4 KiB page, and on a
// virtual machine a fault costs microseconds: asking the kernel for 2 MiB
// pages there takes 512 times fewer. Only capacity not yet written is worth
// advising; pages never written still cost nothing.

#include <cstddef>

namespace landmarc {

// Advises transparent huge pages for the whole 2 MiB pages inside
// [data, data + bytes). A hint: ignored where the kernel does not offer them.
void advise_huge_pages(const void* data, std::size_t bytes);

// For a batch program that builds millions of small objects (a site's tags
// and their id maps): has malloc's main heap grow by `bytes` at once, keeps
// it from shrinking again, and advises 2 MiB pages for that stretch, as
// glibc's malloc.hugetlb=1 tunable would, without an environment variable.
// Returns false (and changes nothing else) where the heap cannot be grown.
bool advise_huge_pages_for_heap(std::size_t bytes);

}  // namespace landmarc
