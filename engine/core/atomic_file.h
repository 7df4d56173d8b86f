#pragma once
// @brief Write an output file so that a failure never leaves it half-written.
//
//   castforge::writeFileAtomically("out/cast.ply", [&](std::ostream& os) { writePly(os, mesh); });
//
// The content goes to "<path>.tmp-<pid>" next to the target, is flushed and checked, then renamed
// over the target. On any exception the temporary file is removed and the exception propagates.
// Temporaries of earlier runs that were killed while writing the same file (their pid is gone) are
// removed first.

#include <filesystem>
#include <functional>
#include <ostream>

namespace castforge {

/// True when no process has this pid: the run that left a "*.tmp-<pid>" file or staging folder was
/// killed, so the leftover can go (writeFileAtomically and OutputFolder use this one rule).
bool processIsGone(long pid);

void writeFileAtomically(const std::filesystem::path& path, const std::function<void(std::ostream&)>& write);

}  // namespace castforge
