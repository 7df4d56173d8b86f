#include "server/tokens.h"

#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/rand.h>
#include <sys/stat.h>

#include <cctype>
#include <fstream>
#include <sstream>

#include "core/error.h"

namespace castforge::server {

namespace {

std::array<uint8_t, 32> sha256(std::string_view data) {
  std::array<uint8_t, 32> digest{};
  unsigned int length = 0;
  if (EVP_Digest(data.data(), data.size(), digest.data(), &length, EVP_sha256(), nullptr) != 1 || length != 32)
    throw Error("SHA-256 failed (OpenSSL EVP_Digest)");
  return digest;
}

std::string hex(const uint8_t* bytes, std::size_t n) {
  static const char* digits = "0123456789abcdef";
  std::string out;
  for (std::size_t i = 0; i < n; ++i) {
    out += digits[bytes[i] >> 4];
    out += digits[bytes[i] & 15];
  }
  return out;
}

int hexDigit(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::string trim(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return {};
  return s.substr(b, s.find_last_not_of(" \t\r\n") - b + 1);
}

}  // namespace

std::string sha256Hex(std::string_view data) {
  const auto d = sha256(data);
  return hex(d.data(), d.size());
}

Sha256Stream::Sha256Stream() : ctx_(EVP_MD_CTX_new()) {
  if (!ctx_ || EVP_DigestInit_ex(static_cast<EVP_MD_CTX*>(ctx_), EVP_sha256(), nullptr) != 1) throw Error("SHA-256 failed (OpenSSL EVP_DigestInit_ex)");
}
Sha256Stream::~Sha256Stream() { EVP_MD_CTX_free(static_cast<EVP_MD_CTX*>(ctx_)); }
void Sha256Stream::update(const void* data, std::size_t size) {
  if (EVP_DigestUpdate(static_cast<EVP_MD_CTX*>(ctx_), data, size) != 1) throw Error("SHA-256 failed (OpenSSL EVP_DigestUpdate)");
}
std::string Sha256Stream::hex() {
  uint8_t digest[32];
  unsigned length = 0;
  if (EVP_DigestFinal_ex(static_cast<EVP_MD_CTX*>(ctx_), digest, &length) != 1 || length != 32)
    throw Error("SHA-256 failed (OpenSSL EVP_DigestFinal_ex)");
  return castforge::server::hex(digest, 32);
}

std::string newToken() {
  uint8_t bytes[32];
  if (RAND_bytes(bytes, sizeof bytes) != 1) throw Error("no random bytes for a token (OpenSSL RAND_bytes)");
  return "cf_" + hex(bytes, sizeof bytes);
}

const char* tokenRoleName(TokenRole role) {
  switch (role) {
    case TokenRole::Admin: return "admin";
    case TokenRole::Metrics: return "metrics";
    case TokenRole::Client: break;
  }
  return "client";
}

TokenRole parseTokenRole(const std::string& name, const std::string& field) {
  for (TokenRole r : {TokenRole::Client, TokenRole::Admin, TokenRole::Metrics})
    if (name == tokenRoleName(r)) return r;
  throw InputError(field + " = " + name + " must be client, admin or metrics");
}

std::string tokenEntry(std::string_view token, std::string_view name, TokenRole role) {
  for (const char c : name)
    if (std::isspace((unsigned char)c) || (unsigned char)c < 0x20)
      throw InputError("--name = " + std::string(name) + ": a token's name has no white space (it is logged as one word)");
  if (std::string_view(name).rfind("role=", 0) == 0) throw InputError("--name = " + std::string(name) + " must not start with role=");
  std::string line = "sha256:" + sha256Hex(token);
  if (!name.empty()) line += " " + std::string(name);
  if (role != TokenRole::Client) line += std::string(" role=") + tokenRoleName(role);
  return line;
}

void appendTokenEntry(const std::filesystem::path& file, const std::string& line) {
  const bool existed = std::filesystem::exists(file);
  std::ofstream out(file, std::ios::app);
  if (!out) throw InputError(file.string() + ": cannot be written");
  if (!existed) ::chmod(file.c_str(), 0600);
  out << line << "\n";
  if (!out.flush()) throw InputError(file.string() + ": cannot be written");
}

void writeClientToken(const std::filesystem::path& file, const std::string& token) {
  std::error_code ec;
  std::filesystem::remove(file, ec);
  appendTokenEntry(file, token);
}

std::string readClientToken(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw InputError(file.string() + ": the token file cannot be read");
  std::string line;
  while (std::getline(in, line)) {
    line = trim(line);
    if (!line.empty() && line[0] != '#') return line;
  }
  throw InputError(file.string() + ": the token file holds no token");
}

TokenFile TokenFile::read(const std::filesystem::path& file) {
  std::ifstream in(file);
  if (!in) throw InputError(file.string() + ": the token file cannot be read");
  TokenFile out;
  std::string line;
  for (int number = 1; std::getline(in, line); ++number) {
    line = trim(line);
    if (line.empty() || line[0] == '#') continue;
    const std::string where = file.string() + ":" + std::to_string(number);
    if (line.rfind("sha256:", 0) != 0 || line.size() < 7 + 64 || (line.size() > 71 && line[71] != ' ' && line[71] != '\t'))
      throw InputError(where + ": expected \"sha256:<64 hex digits> [name]\" (castforge token makes one); a token itself never goes into the server's file");
    Entry e;
    for (int i = 0; i < 32; ++i) {
      const int hi = hexDigit(line[7 + 2 * i]), lo = hexDigit(line[8 + 2 * i]);
      if (hi < 0 || lo < 0) throw InputError(where + ": the hash is not 64 hex digits");
      e.hash[i] = uint8_t(hi * 16 + lo);
    }
    // The rest: the name's words, and a last word role=... (older files: a name of several words).
    std::string rest = line.size() > 71 ? trim(line.substr(71)) : std::string();
    const std::size_t last = rest.find_last_of(" \t");
    const std::string last_word = last == std::string::npos ? rest : rest.substr(last + 1);
    if (last_word.rfind("role=", 0) == 0) {
      e.identity.role = parseTokenRole(last_word.substr(5), where + ": role");
      rest = last == std::string::npos ? std::string() : trim(rest.substr(0, last));
    }
    e.identity.name = rest;
    e.identity.tenant = rest.empty() ? "sha256:" + line.substr(7, 16) : rest;
    out.entries_.push_back(std::move(e));
  }
  if (out.entries_.empty()) throw InputError(file.string() + ": the token file has no entry (castforge token --token-file adds one)");
  return out;
}

std::optional<TokenIdentity> TokenFile::authenticate(std::string_view token) const {
  const auto digest = sha256(token);
  std::optional<TokenIdentity> match;
  for (const Entry& e : entries_)  // no early exit: the time does not depend on which entry matches
    if (CRYPTO_memcmp(e.hash.data(), digest.data(), digest.size()) == 0 && !match) match = e.identity;
  return match;
}

}  // namespace castforge::server
