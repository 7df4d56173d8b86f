#include "server/idempotency.h"

#include <fcntl.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "server/job_store.h"
#include "server/tokens.h"

namespace castforge::server {

namespace fs = std::filesystem;

namespace {
fs::path recordPath(const fs::path& data_dir, const std::string& tenant, const std::string& key) {
  return data_dir / "idempotency" / sha256Hex(tenant + "\n" + key);
}
}  // namespace

void validateIdempotencyKey(const std::string& key) {
  bool ok = !key.empty() && key.size() <= 255;
  for (const char c : key) ok = ok && c > 0x20 && c < 0x7f;
  if (!ok) throw InputError("Idempotency-Key = \"" + key.substr(0, 64) + "\" must be 1 to 255 printable ASCII characters without spaces");
}

IdempotencyRecord recordIdempotencyKey(const fs::path& data_dir, const std::string& tenant, const std::string& key,
                                       const std::string& fingerprint, const std::string& job_id) {
  const fs::path record = recordPath(data_dir, tenant, key);
  fs::create_directories(record.parent_path());
  // Written whole beside the record, then linked to its name: link fails if the name exists, so the
  // record appears complete or not at all, and only one submission makes it.
  const fs::path staged = record.string() + "." + job_id + ".tmp";
  {
    std::ofstream out(staged, std::ios::trunc);
    out << fingerprint << " " << job_id << "\n";
    out.flush();
    if (!out) throw Error(staged.string() + ": cannot be written");
  }
  const int linked = ::link(staged.c_str(), record.c_str());
  const int link_errno = errno;
  std::error_code ec;
  fs::remove(staged, ec);
  if (linked == 0) return {true, job_id, fingerprint};
  if (link_errno != EEXIST) throw Error(record.string() + ": cannot be recorded: " + std::strerror(link_errno));
  std::ifstream in(record);
  IdempotencyRecord r;
  in >> r.fingerprint >> r.job_id;
  if (!in || !isJobId(r.job_id)) throw Error(record.string() + ": not an idempotency record");
  return r;
}

void forgetIdempotencyKey(const fs::path& data_dir, const std::string& tenant, const std::string& key) {
  std::error_code ec;
  fs::remove(recordPath(data_dir, tenant, key), ec);
}

}  // namespace castforge::server
