#pragma once
// @brief The strict reader of JSON objects that every castforge input file uses (design jobs, load
// cases, thermal captures): each field is read by name into a typed value, a wrong type or value is
// an InputError naming the file, the field's path and the value, and `finish()` refuses every key
// nobody asked for, so a typo is never silently ignored.
//
//   JsonFields top(doc, "", "job.json");
//   if (auto p = top.object("pattern")) { p->number("cells", job.cells); p->finish(); }
//   top.finish();   // "job.json: pattern.cels is not a known field (expected one of: cells, ...)"
//
// The messages share the vocabulary of core/checks.h (the options' validate):
//   "<file>: <path> = <value> <problem>"   a value that is wrong ("regions[2].radius_mm = -1 must be a positive number")
//   "<file>: <path> <problem>"             a field that is missing, unknown or contradicts another
// A null value counts as absent. nlohmann::json is header-only and a dependency of every module that
// reads files; this header is included by .cpp files only.

#include <nlohmann/json.hpp>

#include <cmath>
#include <initializer_list>
#include <optional>
#include <string>
#include <type_traits>
#include <vector>

#include "core/error.h"
#include "core/text.h"

namespace castforge {

class JsonFields {
 public:
  /// `path`: where this object sits in the document ("" at the top); `source`: the file, for messages;
  /// `schema_hint`: appended to the unknown-field message (e.g. where the format is documented).
  JsonFields(const nlohmann::json& object, std::string path, std::string source, std::string schema_hint = "")
      : object_(object), path_(std::move(path)), source_(std::move(source)), hint_(std::move(schema_hint)) {
    if (!object.is_object()) fail(path_.empty() ? "the document" : path_, object, "must be a JSON object");
  }

  /// Declares the keys this object may hold, so that finish()'s message lists them all even where
  /// some are only read conditionally.
  JsonFields& allow(std::initializer_list<const char*> keys) {
    for (const char* k : keys) remember(k);
    return *this;
  }

  /// After every field is read: a key no reader asked for is an error (it is a typo or a field of
  /// another version).
  void finish() const {
    for (const auto& [key, value] : object_.items()) {
      if (isKnown(key)) continue;
      std::string list;
      for (const std::string& k : known_) list += (list.empty() ? "" : ", ") + k;
      std::string why = "is not a known field";
      if (!list.empty()) why += " (expected one of: " + list + ")";
      if (!hint_.empty()) why += " (" + hint_ + ")";
      fail(name(key), why);
    }
  }

  /// Whether the key is present (and not null).
  bool has(const char* key) { return find(key) != nullptr; }
  /// The value of a key that must be present: "<path>.<key> is missing (<why>)" otherwise.
  const nlohmann::json& required(const char* key, const std::string& why = "") {
    const nlohmann::json* v = find(key);
    if (!v) fail(name(key), "is missing" + (why.empty() ? std::string() : " (" + why + ")"));
    return *v;
  }

  /// A finite number into `out` (left unchanged when the key is absent). Integers must be whole, and
  /// unsigned ones non-negative; `whole_floats`: 4.0 counts as whole (some writers emit every number
  /// as floating point).
  template <class T>
  void number(const char* key, T& out, bool whole_floats = false) {
    if (const nlohmann::json* v = find(key)) out = numberValue<T>(*v, name(key), whole_floats);
  }
  /// A number in [lo, hi] (closed) or (lo, hi) (open).
  template <class T>
  void numberIn(const char* key, T& out, double lo, double hi, bool open = false, bool whole_floats = false) {
    const nlohmann::json* v = find(key);
    if (!v) return;
    const T x = numberValue<T>(*v, name(key), whole_floats);
    if (open ? !(double(x) > lo && double(x) < hi) : !(double(x) >= lo && double(x) <= hi))
      fail(name(key), *v,
           "must be in " + std::string(open ? "(" : "[") + formatNumber(lo) + ", " + formatNumber(hi) + (open ? ")" : "]"));
    out = x;
  }
  /// A number > 0.
  void positive(const char* key, double& out) {
    const nlohmann::json* v = find(key);
    if (!v) return;
    const double x = numberValue<double>(*v, name(key), false);
    if (!(x > 0)) fail(name(key), *v, "must be a positive number");
    out = x;
  }
  void optionalNumber(const char* key, std::optional<double>& out) {
    if (const nlohmann::json* v = find(key)) out = numberValue<double>(*v, name(key), false);
  }
  /// An array of three numbers [x, y, z] into out[0..2].
  template <class V>
  void vector3(const char* key, V& out) {
    if (const nlohmann::json* v = find(key)) vector3Value(*v, name(key), out);
  }
  /// true or false into `out` (unchanged when absent).
  void boolean(const char* key, bool& out) {
    const nlohmann::json* v = find(key);
    if (!v) return;
    if (!v->is_boolean()) fail(name(key), *v, "must be true or false");
    out = v->get<bool>();
  }
  void string(const char* key, std::string& out) {
    const nlohmann::json* v = find(key);
    if (!v) return;
    if (!v->is_string()) fail(name(key), *v, "must be a string");
    out = v->get<std::string>();
  }
  /// A string that is not empty.
  void nonEmptyString(const char* key, std::string& out) {
    const nlohmann::json* v = find(key);
    if (!v) return;
    if (!v->is_string() || v->get<std::string>().empty()) fail(name(key), *v, "must be a non-empty string");
    out = v->get<std::string>();
  }
  /// An array (nullptr when absent).
  const nlohmann::json* array(const char* key) {
    const nlohmann::json* v = find(key);
    if (v && !v->is_array()) fail(name(key), *v, "must be an array");
    return v;
  }
  /// The raw value of a field with its own grammar (nullptr when absent); the caller checks it.
  const nlohmann::json* value(const char* key) { return find(key); }
  /// A nested object, or nullopt when absent.
  std::optional<JsonFields> object(const char* key) {
    const nlohmann::json* v = find(key);
    if (!v) return std::nullopt;
    return JsonFields(*v, name(key), source_, hint_);
  }
  /// Element i of an array this object holds, as an object: path "<key>[i]".
  JsonFields element(const nlohmann::json& array, const char* key, std::size_t i) const {
    return JsonFields(array[i], name(key) + "[" + std::to_string(i) + "]", source_, hint_);
  }

  /// The path of a field of this object, as messages spell it ("pattern.cells").
  std::string name(const std::string& key) const { return path_.empty() ? key : path_ + "." + key; }
  const std::string& path() const { return path_; }
  const std::string& source() const { return source_; }

  /// The checks above on a value at hand (an array element, say), by its full path.
  template <class T>
  T numberValue(const nlohmann::json& v, const std::string& field, bool whole_floats = false) const {
    if (!v.is_number()) fail(field, v, "must be a number");
    if constexpr (std::is_integral_v<T>) {
      const bool whole = v.is_number_integer() ||
                         (whole_floats && std::isfinite(v.get<double>()) && v.get<double>() == std::floor(v.get<double>()));
      const bool negative = v.is_number_integer() ? (!v.is_number_unsigned() && v.get<long long>() < 0) : v.get<double>() < 0;
      if (!whole || (std::is_unsigned_v<T> && negative))
        fail(field, v, "must be a " + std::string(std::is_unsigned_v<T> ? "non-negative " : "") + "whole number");
      if (v.is_number_integer()) return v.get<T>();
      return T(v.get<double>());
    } else {
      const T x = v.get<T>();
      if (!std::isfinite(double(x))) fail(field, v, "must be a finite number");
      return x;
    }
  }
  template <class V>
  void vector3Value(const nlohmann::json& v, const std::string& field, V& out) const {
    if (!v.is_array() || v.size() != 3) fail(field, v, "must be an array of 3 numbers [x, y, z]");
    for (std::size_t a = 0; a < 3; ++a) out[a] = numberValue<double>(v[a], field + "[" + std::to_string(a) + "]");
  }

  /// "<file>: <field> <why>".
  [[noreturn]] void fail(const std::string& field, const std::string& why) const {
    throw InputError(source_ + ": " + field + " " + why);
  }
  /// "<file>: <field> = <value> <why>" (long values shortened).
  [[noreturn]] void fail(const std::string& field, const nlohmann::json& value, const std::string& why) const {
    throw InputError(source_ + ": " + field + " = " + shown(value) + " " + why);
  }
  /// The value as JSON, at most 60 characters.
  static std::string shown(const nlohmann::json& value) {
    std::string s = value.dump();
    if (s.size() > 60) s = s.substr(0, 57) + "...";
    return s;
  }

 private:
  const nlohmann::json* find(const char* key) {
    remember(key);
    const auto it = object_.find(key);
    return it == object_.end() || it->is_null() ? nullptr : &*it;
  }
  void remember(const char* key) {
    if (!isKnown(key)) known_.emplace_back(key);
  }
  bool isKnown(const std::string& key) const {
    for (const std::string& k : known_)
      if (k == key) return true;
    return false;
  }

  const nlohmann::json& object_;
  std::string path_, source_, hint_;
  std::vector<std::string> known_;  // in the order they were asked for
};

}  // namespace castforge
