#pragma once
// @brief Retried submissions (docs/server.md "Retried submissions"): POST /v1/jobs with an
// `Idempotency-Key` header makes one job however often it is sent. The key is remembered per tenant on
// the data store, with a fingerprint of what was submitted (the parts' names, file names and bytes,
// not the multipart boundary, which every client draws anew), so every serve on a shared store
// agrees:
//
//   DATA/idempotency/<sha256 of tenant and key>     "<fingerprint> <job id>\n", made with link(2)
//
//   const IdempotencyRecord r = recordIdempotencyKey(data, tenant, key, fingerprint, new_id);
//   if (!r.fresh && r.fingerprint != fingerprint) -> 422;  if (!r.fresh) -> the job r.job_id
#include <filesystem>
#include <string>

namespace castforge::server {

/// 1 to 255 printable ASCII characters (no spaces); InputError naming the header and the value.
void validateIdempotencyKey(const std::string& key);

struct IdempotencyRecord {
  bool fresh = false;       ///< this call recorded the key (the submission goes on with its own job)
  std::string job_id;       ///< the job the key names (this call's, or the first submission's)
  std::string fingerprint;  ///< what the first submission sent
};

/// Records `key` of `tenant` for `job_id` unless it has a record already, atomically (link(2): one of
/// two racing submissions wins, on NFS as well); returns the record that holds.
IdempotencyRecord recordIdempotencyKey(const std::filesystem::path& data_dir, const std::string& tenant, const std::string& key,
                                       const std::string& fingerprint, const std::string& job_id);
/// Forgets a key whose job could not be queued after all.
void forgetIdempotencyKey(const std::filesystem::path& data_dir, const std::string& tenant, const std::string& key);

}  // namespace castforge::server
