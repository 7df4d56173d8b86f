#include "core/error.h"

#include <sstream>

namespace castforge::detail {

void assertionFailed(const char* expr, const std::string& msg, const char* file, int line) {
  std::ostringstream s;
  s << "internal error: " << msg << " (" << expr << " failed at " << file << ":" << line << ")";
  throw Error(s.str());
}

}  // namespace castforge::detail

#include <cerrno>

namespace castforge {

bool isTransientErrno(int e) {
  switch (e) {
    case ENOSPC:
    case EDQUOT:
    case EIO:
    case ESTALE:
    case EAGAIN:
    case EBUSY:
    case ENOLCK:
    case ETIMEDOUT:
    case ENOMEM:
    case EINTR:
      return true;
    default:
      return false;
  }
}

}  // namespace castforge
