#pragma once
// @brief Bearer tokens of the design server (docs/server.md "Security"): the server keeps only their
// SHA-256 hashes, one per line of its token file, and compares a request's token with every entry in
// constant time, so neither the file nor the timing of a refusal gives a token away.
//
//   const std::string token = newToken();                 // shown once to the operator
//   appendTokenEntry("tokens", tokenEntry(token, "clinic-a"));
//   TokenFile tokens = TokenFile::read("tokens");
//   if (auto who = tokens.authenticate(bearer)) log(*who);   // the entry's name, or none: 401
//
// Token file lines: "sha256:<64 hex digits> [name]"; blank lines and lines starting with # are ignored.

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
/// A fresh token: "cf_" and 64 hex digits of 32 random bytes (OpenSSL RAND_bytes).
std::string newToken();
/// The token file's line for `token`: "sha256:<hex> <name>".
std::string tokenEntry(std::string_view token, std::string_view name);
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
  /// The name of the entry whose hash is the token's ("" when the line has none), or none. Every entry
  /// is compared, each in constant time (CRYPTO_memcmp).
  std::optional<std::string> authenticate(std::string_view token) const;
  std::size_t size() const { return entries_.size(); }

 private:
  struct Entry {
    std::array<uint8_t, 32> hash;
    std::string name;
  };
  std::vector<Entry> entries_;
};

}  // namespace castforge::server
