#pragma once
// @brief Exceptions used across castforge.
//
// Every error names the input, the field and the value, and what was expected:
//   throw InputError("mesh.stl: facet 12: vertex 2 has a NaN coordinate");
// The command line catches them once: InputError exits 2 (bad input), Error exits 1.

#include <stdexcept>
#include <string>

namespace castforge {

/// A failure of castforge itself or of the system (device lost, out of memory, disk full).
class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& message) : std::runtime_error(message) {}
};

/// The user's input is wrong: a file, a parameter, a value. The command line exits with code 2.
class InputError : public Error {
 public:
  explicit InputError(const std::string& message) : Error(message) {}
};

/// A passing failure of the machine or the store the work is on, not of the input or of castforge:
/// a full disk, a stale NFS handle, an I/O error. The same work may succeed later; the design server
/// runs the job again with backoff (docs/server.md "Errors that retry"). The command line exits 1.
class TransientError : public Error {
 public:
  explicit TransientError(const std::string& message) : Error(message) {}
};

/// An output folder another run holds (its lock). The user can wait or choose another folder (exit
/// 2); the design server waits and retries, as the holder may be a dead node's NFS lease.
class FolderBusyError : public InputError {
 public:
  explicit FolderBusyError(const std::string& message) : InputError(message) {}
};

/// True for errno values that mean "the machine or the store, for now": ENOSPC, EDQUOT, EIO, ESTALE,
/// EAGAIN, EBUSY, ENOLCK, ETIMEDOUT, ENOMEM, EINTR.
bool isTransientErrno(int error_number);

/// The operation was cancelled by a progress callback.
class Cancelled : public Error {
 public:
  explicit Cancelled(const std::string& stage) : Error("cancelled during " + stage) {}
};

/// Invariant check that stays on in every build type (the build never defines NDEBUG).
#define CASTFORGE_ASSERT(cond, msg)                                                       \
  do {                                                                                    \
    if (!(cond)) ::castforge::detail::assertionFailed(#cond, msg, __FILE__, __LINE__);   \
  } while (0)

namespace detail {
[[noreturn]] void assertionFailed(const char* expr, const std::string& msg, const char* file, int line);
}

}  // namespace castforge
