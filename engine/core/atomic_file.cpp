#include "core/atomic_file.h"

#include <unistd.h>

#include <fstream>
#include <string>

#include "core/error.h"

namespace castforge {

void writeFileAtomically(const std::filesystem::path& path, const std::function<void(std::ostream&)>& write) {
  namespace fs = std::filesystem;
  if (path.has_parent_path() && !fs::exists(path.parent_path()))
    throw InputError(path.string() + ": output folder " + path.parent_path().string() + " does not exist");
  fs::path tmp = path;
  tmp += ".tmp-" + std::to_string(::getpid());
  try {
    {
      std::ofstream os(tmp, std::ios::binary | std::ios::trunc);
      if (!os) throw Error(path.string() + ": cannot open " + tmp.string() + " for writing");
      write(os);
      os.flush();
      if (!os) throw Error(path.string() + ": write failed (disk full?)");
    }
    fs::rename(tmp, path);
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
}

}  // namespace castforge
