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

}  // namespace landmarc
