#pragma once
// @brief Bearer tokens of the design server (docs/server.md "Security"): the server keeps only their
// SHA-256 hashes, one per line of its token file, and compares a request's token with every entry in
// constant time, so neither the file nor the timing of a refusal gives a token away.
//
//   const std::string token = newToken();                 // shown once to the operator
//   appendTokenEntry("tokens", tokenEntry(token, "clinic-a"));
//   TokenFile tokens = TokenFile::read("tokens");
//   if (auto who = tokens.authenticate(bearer)) log(who->name);   // the entry, or none: 401
//
// Token file lines: "sha256:<64 hex digits> [name] [role=client|admin|metrics]"; blank lines and lines
// starting with # are ignored. Roles (docs/server.md "Tenants"): a client token submits jobs and sees
// only its tenant's jobs; an admin token sees every job; a metrics token reads /metrics only.

#include <array>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

namespace castforge::server {

/// SHA-256 of `data` as 64 lowercase hex digits (OpenSSL).
std::string sha256Hex(std::string_view data);
/// SHA-256 of data given in pieces (OpenSSL EVP): update() as often as needed, then hex() once.
class Sha256Stream {
 public:
  Sha256Stream();
  ~Sha256Stream();
  Sha256Stream(const Sha256Stream&) = delete;
  Sha256Stream& operator=(const Sha256Stream&) = delete;
  void update(const void* data, std::size_t size);
  void update(std::string_view data) { update(data.data(), data.size()); }
  /// The digest as 64 lowercase hex digits; the stream is finished after it.
  std::string hex();

 private:
  void* ctx_;  // EVP_MD_CTX
};
/// A fresh token: "cf_" and 64 hex digits of 32 random bytes (OpenSSL RAND_bytes).
std::string newToken();
enum class TokenRole { Client, Admin, Metrics };
/// "client", "admin", "metrics".
const char* tokenRoleName(TokenRole role);
/// The role named `name`; InputError naming `field` otherwise.
TokenRole parseTokenRole(const std::string& name, const std::string& field);

/// Who a request's token is.
struct TokenIdentity {
  std::string name;    ///< the entry's name ("" when the line has none)
  TokenRole role = TokenRole::Client;
  /// The jobs' owner: the name, so a clinic's tokens (several, or one replaced) share its jobs; an
  /// unnamed token is its own tenant ("sha256:" and its hash's first 16 digits).
  std::string tenant;
};

/// The token file's line for `token`: "sha256:<hex> <name>[ role=<role>]" (no role word for clients).
/// InputError for a name with white space or one starting "role=".
std::string tokenEntry(std::string_view token, std::string_view name, TokenRole role = TokenRole::Client);
/// Appends `line` to the token file (created with mode 0600 when missing).
void appendTokenEntry(const std::filesystem::path& file, const std::string& line);
/// Writes a client's token file: the token alone, mode 0600, replacing what was there.
void writeClientToken(const std::filesystem::path& file, const std::string& token);
/// A client's token file: its first line that is neither blank nor a comment, trimmed. InputError
/// naming the file when it has none or it cannot be read.
std::string readClientToken(const std::filesystem::path& file);

class TokenFile {
 public:
  /// InputError naming the file and the line for a line that is not "sha256:<64 hex> [name]", and for
  /// a file without any entry (a server nobody could use).
  static TokenFile read(const std::filesystem::path& file);
  /// The entry whose hash is the token's, or none. Every entry is compared, each in constant time
  /// (CRYPTO_memcmp).
  std::optional<TokenIdentity> authenticate(std::string_view token) const;
  std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::array<uint8_t, 32> hash;
    TokenIdentity identity;
  };
  std::vector<Entry> entries_;
};

}  // namespace castforge::server
