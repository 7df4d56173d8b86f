#pragma once
// @brief What this machine can give a job: its physical memory (the figure the memory checks of the
// design and of the FEA compare their estimates with).
//
//   double bytes = castforge::physicalMemoryBytes();   // 0 where the system does not say

#include <unistd.h>

namespace castforge {

/// This machine's physical memory, bytes; 0 where sysconf does not know it.
inline double physicalMemoryBytes() {
  const long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGE_SIZE);
  return pages > 0 && page > 0 ? double(pages) * double(page) : 0.0;
}

}  // namespace castforge
