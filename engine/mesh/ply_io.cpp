#include "mesh/ply_io.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <optional>
#include <string_view>

#include "core/error.h"

namespace castforge::mesh::detail {
namespace {

enum class PlyType : uint8_t { kInt8, kUint8, kInt16, kUint16, kInt32, kUint32, kFloat32, kFloat64 };

std::optional<PlyType> parseType(std::string_view s) {
  if (s == "char" || s == "int8") return PlyType::kInt8;
  if (s == "uchar" || s == "uint8") return PlyType::kUint8;
  if (s == "short" || s == "int16") return PlyType::kInt16;
  if (s == "ushort" || s == "uint16") return PlyType::kUint16;
  if (s == "int" || s == "int32") return PlyType::kInt32;
  if (s == "uint" || s == "uint32") return PlyType::kUint32;
  if (s == "float" || s == "float32") return PlyType::kFloat32;
  if (s == "double" || s == "float64") return PlyType::kFloat64;
  return std::nullopt;
}

std::size_t sizeOf(PlyType t) {
  switch (t) {
    case PlyType::kInt8:
    case PlyType::kUint8: return 1;
    case PlyType::kInt16:
    case PlyType::kUint16: return 2;
    case PlyType::kInt32:
    case PlyType::kUint32:
    case PlyType::kFloat32: return 4;
    case PlyType::kFloat64: return 8;
  }
  return 0;
}

struct Property {
  std::string name;
  PlyType type = PlyType::kFloat32;  // the item type for a list
  bool list = false;
  PlyType count_type = PlyType::kUint8;
};

struct Element {
  std::string name;
  uint64_t count = 0;
  std::vector<Property> properties;
};

enum class Encoding { kAscii, kLittleEndian, kBigEndian };

std::vector<std::string_view> splitWords(std::string_view line) {
  std::vector<std::string_view> words;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    std::size_t j = i;
    while (j < line.size() && !std::isspace(static_cast<unsigned char>(line[j]))) ++j;
    if (j > i) words.push_back(line.substr(i, j - i));
    i = j;
  }
  return words;
}

// Thrown by the cursor when the data ends early; parsePly adds where that happened.
struct EndOfData {};
struct BadNumber {
  std::string token;
};

class Cursor {
 public:
  Cursor(const std::string& content, std::size_t begin, Encoding encoding)
      : p_(content.data() + begin), end_(content.data() + content.size()), encoding_(encoding) {}

  std::size_t remaining() const { return static_cast<std::size_t>(end_ - p_); }

  double read(PlyType type) { return encoding_ == Encoding::kAscii ? readText(type) : readBinary(type); }

 private:
  double readText(PlyType type) {
    while (p_ < end_ && std::isspace(static_cast<unsigned char>(*p_))) ++p_;
    const char* start = p_;
    while (p_ < end_ && !std::isspace(static_cast<unsigned char>(*p_))) ++p_;
    if (start == p_) throw EndOfData{};
    // from_chars takes no leading '+', which some writers emit.
    const char* first = (*start == '+' && p_ - start > 1) ? start + 1 : start;
    // A float property is parsed as float: the shortest text of a float names that float, but read
    // as double it would give the nearest double instead.
    auto parse = [&](auto value) -> double {
      const auto [ptr, ec] = std::from_chars(first, p_, value);
      if (ec != std::errc() || ptr != p_) throw BadNumber{std::string(start, std::min<std::size_t>(p_ - start, 40))};
      return static_cast<double>(value);
    };
    return type == PlyType::kFloat32 ? parse(0.0f) : parse(0.0);
  }

  template <typename T>
  T take() {
    if (remaining() < sizeof(T)) throw EndOfData{};
    std::array<char, sizeof(T)> bytes;
    std::memcpy(bytes.data(), p_, sizeof(T));
    p_ += sizeof(T);
    const bool file_little = encoding_ == Encoding::kLittleEndian;
    if (file_little != (std::endian::native == std::endian::little)) std::reverse(bytes.begin(), bytes.end());
    return std::bit_cast<T>(bytes);
  }

  double readBinary(PlyType type) {
    switch (type) {
      case PlyType::kInt8: return take<int8_t>();
      case PlyType::kUint8: return take<uint8_t>();
      case PlyType::kInt16: return take<int16_t>();
      case PlyType::kUint16: return take<uint16_t>();
      case PlyType::kInt32: return take<int32_t>();
      case PlyType::kUint32: return take<uint32_t>();
      case PlyType::kFloat32: return take<float>();
      case PlyType::kFloat64: return take<double>();
    }
    return 0;
  }

  const char* p_;
  const char* end_;
  Encoding encoding_;
};

// A list count or a vertex index must be a whole number; a text file could hold "2.5".
int64_t wholeNumber(double value, const std::string& what) {
  if (!(std::floor(value) == value) || std::abs(value) > 9.0e15)
    throw InputError(what + " is " + std::to_string(value) + ", not a whole number");
  return static_cast<int64_t>(value);
}

struct Header {
  Encoding encoding = Encoding::kAscii;
  std::string format_name;
  std::vector<Element> elements;
  std::size_t body = 0;  // offset of the first byte after end_header's line
};

Header parseHeader(const std::string& content, const std::string& name) {
  if (content.compare(0, 3, "ply") != 0 || content.size() < 4 || (content[3] != '\n' && content[3] != '\r'))
    throw InputError(name + ": does not start with 'ply' (not a PLY file)");
  Header h;
  bool have_format = false;
  std::size_t pos = 0, line_number = 0;
  while (true) {
    if (pos >= content.size())
      throw InputError(name + ": PLY header has no end_header line (truncated, or not a PLY file)");
    std::size_t eol = content.find('\n', pos);
    if (eol == std::string::npos) eol = content.size();
    std::string_view line(content.data() + pos, eol - pos);
    pos = eol + 1;
    ++line_number;
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    const auto w = splitWords(line);
    const std::string where = name + ": PLY header line " + std::to_string(line_number);
    if (line_number == 1 || w.empty() || w[0] == "comment" || w[0] == "obj_info") continue;
    if (w[0] == "end_header") {
      h.body = std::min(pos, content.size());
      break;
    }
    if (w[0] == "format") {
      if (w.size() < 2) throw InputError(where + ": 'format' without an encoding");
      if (w[1] == "ascii") h.encoding = Encoding::kAscii;
      else if (w[1] == "binary_little_endian") h.encoding = Encoding::kLittleEndian;
      else if (w[1] == "binary_big_endian") h.encoding = Encoding::kBigEndian;
      else throw InputError(where + ": unknown PLY format '" + std::string(w[1]) + "'");
      h.format_name = std::string(w[1]);
      have_format = true;
    } else if (w[0] == "element") {
      Element e;
      if (w.size() != 3) throw InputError(where + ": expected 'element <name> <count>'");
      e.name = std::string(w[1]);
      const auto [ptr, ec] = std::from_chars(w[2].data(), w[2].data() + w[2].size(), e.count);
      if (ec != std::errc() || ptr != w[2].data() + w[2].size())
        throw InputError(where + ": element count '" + std::string(w[2]) + "' is not a number");
      h.elements.push_back(std::move(e));
    } else if (w[0] == "property") {
      if (h.elements.empty()) throw InputError(where + ": property before any element");
      Property p;
      if (w.size() == 5 && w[1] == "list") {
        const auto count_type = parseType(w[2]), item_type = parseType(w[3]);
        if (!count_type || !item_type)
          throw InputError(where + ": unknown PLY type in '" + std::string(line) + "'");
        p.list = true;
        p.count_type = *count_type;
        p.type = *item_type;
        p.name = std::string(w[4]);
      } else if (w.size() == 3) {
        const auto type = parseType(w[1]);
        if (!type) throw InputError(where + ": unknown PLY type '" + std::string(w[1]) + "'");
        p.type = *type;
        p.name = std::string(w[2]);
      } else {
        throw InputError(where + ": expected 'property <type> <name>' or 'property list <type> <type> <name>'");
      }
      for (const Property& q : h.elements.back().properties)
        if (q.name == p.name)
          throw InputError(where + ": property '" + p.name + "' appears twice in element '" +
                           h.elements.back().name + "'");
      h.elements.back().properties.push_back(std::move(p));
    } else {
      throw InputError(where + ": unexpected '" + std::string(w[0]) + "'");
    }
  }
  if (!have_format) throw InputError(name + ": PLY header has no format line");
  return h;
}

}  // namespace

RawMesh parsePly(const std::string& content, const std::string& name) {
  const Header header = parseHeader(content, name);
  RawMesh raw;
  raw.format = "PLY (" + header.format_name + ")";
  Cursor cursor(content, header.body, header.encoding);
  bool have_vertices = false, have_faces = false;

  for (const Element& element : header.elements) {
    const bool is_vertex = element.name == "vertex" && !have_vertices;
    const bool is_face = element.name == "face" && !have_faces;
    // Refuse counts the remaining bytes cannot hold before allocating for them.
    std::size_t min_bytes = 0;
    for (const Property& p : element.properties)
      min_bytes += header.encoding == Encoding::kAscii ? 2 : sizeOf(p.list ? p.count_type : p.type);
    // A text value needs a character and a separator, except the file's very last one.
    const std::size_t room = cursor.remaining() + (header.encoding == Encoding::kAscii ? 1 : 0);
    if (min_bytes > 0 && element.count > room / min_bytes)
      throw InputError(name + ": header declares " + std::to_string(element.count) + " '" + element.name +
                       "' elements, but only " + std::to_string(cursor.remaining()) +
                       " bytes of data follow (truncated?)");

    int xyz[3] = {-1, -1, -1};
    int indices = -1;
    std::vector<std::vector<double>*> target(element.properties.size(), nullptr);
    for (std::size_t k = 0; k < element.properties.size(); ++k) {
      const Property& p = element.properties[k];
      if (is_vertex && !p.list) {
        if (p.name == "x") xyz[0] = static_cast<int>(k);
        else if (p.name == "y") xyz[1] = static_cast<int>(k);
        else if (p.name == "z") xyz[2] = static_cast<int>(k);
        else target[k] = &raw.vertex_properties[p.name];
      } else if (is_face) {
        if (p.list && indices < 0 && (p.name == "vertex_indices" || p.name == "vertex_index"))
          indices = static_cast<int>(k);
        else if (!p.list)
          target[k] = &raw.face_properties[p.name];
      }
    }
    if (is_vertex && (xyz[0] < 0 || xyz[1] < 0 || xyz[2] < 0))
      throw InputError(name + ": the vertex element lacks scalar x, y and z properties");
    if (is_face && indices < 0)
      throw InputError(name + ": the face element has no 'vertex_indices' list");
    for (auto* t : target)
      if (t) t->reserve(element.count);
    if (is_vertex) raw.points.resize(element.count);

    uint64_t item = 0;
    try {
      for (; item < element.count; ++item) {
        for (std::size_t k = 0; k < element.properties.size(); ++k) {
          const Property& p = element.properties[k];
          if (p.list) {
            const int64_t n = wholeNumber(cursor.read(p.count_type), name + ": " + element.name + " " +
                                                                         std::to_string(item) + ": list length");
            if (n < 0) throw InputError(name + ": " + element.name + " " + std::to_string(item) + ": negative list length");
            if (static_cast<int>(k) == indices) {
              if (n < 3)
                throw InputError(name + ": face " + std::to_string(item) + " has " + std::to_string(n) +
                                 " vertices (a face needs at least 3)");
              for (int64_t j = 0; j < n; ++j)
                raw.polygon_indices.push_back(wholeNumber(
                    cursor.read(p.type), name + ": face " + std::to_string(item) + ": vertex index"));
              raw.polygon_offsets.push_back(static_cast<uint32_t>(raw.polygon_indices.size()));
            } else {
              for (int64_t j = 0; j < n; ++j) cursor.read(p.type);
            }
          } else {
            const double value = cursor.read(p.type);
            if (is_vertex && (static_cast<int>(k) == xyz[0] || static_cast<int>(k) == xyz[1] ||
                              static_cast<int>(k) == xyz[2]))
              raw.points[item][static_cast<int>(k) == xyz[0] ? 0 : static_cast<int>(k) == xyz[1] ? 1 : 2] = value;
            else if (target[k])
              target[k]->push_back(value);
          }
        }
      }
    } catch (const EndOfData&) {
      throw InputError(name + ": the file ends inside " + element.name + " " + std::to_string(item) + " of " +
                       std::to_string(element.count) + " (truncated)");
    } catch (const BadNumber& bad) {
      throw InputError(name + ": " + element.name + " " + std::to_string(item) + ": '" + bad.token +
                       "' is not a number");
    }
    have_vertices = have_vertices || is_vertex;
    have_faces = have_faces || is_face;
  }
  if (!have_vertices) throw InputError(name + ": the PLY file has no vertex element");
  if (!have_faces) throw InputError(name + ": the PLY file has no face element (a point cloud, not a mesh)");
  return raw;
}

namespace {

void checkPropertyName(const std::string& property, const char* kind, const std::string& name) {
  const bool bad = property.empty() ||
                   std::any_of(property.begin(), property.end(), [](char c) {
                     return std::isspace(static_cast<unsigned char>(c)) || !std::isprint(static_cast<unsigned char>(c));
                   });
  if (bad)
    throw InputError(name + ": cannot write " + kind + " property '" + property +
                     "' to PLY: a name must be non-empty printable text without spaces");
  const bool reserved = std::string_view(kind) == "vertex" ? (property == "x" || property == "y" || property == "z")
                                                          : (property == "vertex_indices");
  if (reserved) throw InputError(name + ": " + kind + " property '" + property + "' clashes with PLY's own field");
}

class Out {
 public:
  explicit Out(bool ascii) : ascii_(ascii) {}
  template <typename T>
  void value(T v) {
    if (ascii_) {
      char buf[32];
      const auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, v);
      (void)ec;
      text_.append(buf, ptr);
      text_.push_back(' ');
    } else {
      auto bytes = std::bit_cast<std::array<char, sizeof(T)>>(v);
      if constexpr (std::endian::native == std::endian::big) std::reverse(bytes.begin(), bytes.end());
      text_.append(bytes.data(), bytes.size());
    }
  }
  void endRecord() {
    if (ascii_) text_.back() = '\n';
  }
  std::string& data() { return text_; }

 private:
  bool ascii_;
  std::string text_;
};

}  // namespace

void writePly(std::ostream& os, const TriangleMesh& mesh, const PlyWriteSettings& s, const std::string& name) {
  for (const auto& [property, values] : mesh.vertex_properties) checkPropertyName(property, "vertex", name);
  for (const auto& [property, values] : mesh.face_properties) checkPropertyName(property, "face", name);
  const char* position_type = s.double_positions ? "double" : "float";
  const char* property_type = s.double_properties ? "double" : "float";

  std::string header = "ply\nformat ";
  header += s.ascii ? "ascii 1.0\n" : "binary_little_endian 1.0\n";
  header += "comment written by castforge, units mm\n";
  header += "element vertex " + std::to_string(mesh.vertexCount()) + "\n";
  for (const char* axis : {"x", "y", "z"}) header += std::string("property ") + position_type + " " + axis + "\n";
  for (const auto& [property, values] : mesh.vertex_properties)
    header += std::string("property ") + property_type + " " + property + "\n";
  header += "element face " + std::to_string(mesh.faceCount()) + "\n";
  header += "property list uchar int vertex_indices\n";
  for (const auto& [property, values] : mesh.face_properties)
    header += std::string("property ") + property_type + " " + property + "\n";
  header += "end_header\n";
  os.write(header.data(), static_cast<std::streamsize>(header.size()));

  Out out(s.ascii);
  std::vector<const std::vector<double>*> vprops, fprops;
  for (const auto& [property, values] : mesh.vertex_properties) vprops.push_back(&values);
  for (const auto& [property, values] : mesh.face_properties) fprops.push_back(&values);
  for (std::size_t v = 0; v < mesh.vertexCount(); ++v) {
    for (int k = 0; k < 3; ++k) {
      if (s.double_positions) out.value(mesh.positions[v][k]);
      else out.value(static_cast<float>(mesh.positions[v][k]));
    }
    for (const auto* values : vprops) {
      if (s.double_properties) out.value((*values)[v]);
      else out.value(static_cast<float>((*values)[v]));
    }
    out.endRecord();
  }
  for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
    if (s.ascii) out.value(3);
    else out.value(static_cast<uint8_t>(3));
    for (uint32_t v : mesh.triangles[f]) out.value(static_cast<int32_t>(v));
    for (const auto* values : fprops) {
      if (s.double_properties) out.value((*values)[f]);
      else out.value(static_cast<float>((*values)[f]));
    }
    out.endRecord();
  }
  os.write(out.data().data(), static_cast<std::streamsize>(out.data().size()));
}

}  // namespace castforge::mesh::detail
