#include "mesh/mesh_io.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cctype>
#include <charconv>
#include <cmath>
#include <cstring>
#include <fstream>
#include <iterator>
#include <sstream>
#include <string_view>

#include "core/atomic_file.h"
#include "core/error.h"
#include "core/text.h"
#include "mesh/cgal_bridge.h"
#include "mesh/mesh_topology.h"
#include "mesh/ply_io.h"

namespace castforge::mesh {
namespace {

using detail::RawMesh;

std::string readWholeFile(const std::filesystem::path& path, const std::string& name) {
  std::error_code ec;
  if (!std::filesystem::exists(path, ec)) throw InputError(name + ": file not found");
  if (std::filesystem::is_directory(path, ec)) throw InputError(name + ": is a folder, not a mesh file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(name + ": cannot open the file for reading");
  std::string content((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  if (in.bad()) throw InputError(name + ": reading the file failed");
  if (content.empty()) throw InputError(name + ": the file is empty");
  return content;
}

// Text formats hold no NUL and few control characters; a binary or random file fails this quickly.
bool looksLikeText(const std::string& content) {
  const std::size_t n = std::min<std::size_t>(content.size(), 4096);
  for (std::size_t i = 0; i < n; ++i) {
    const auto c = static_cast<unsigned char>(content[i]);
    if (c == 0 || (c < 0x20 && c != '\t' && c != '\n' && c != '\r' && c != '\f' && c != '\v')) return false;
  }
  return true;
}

std::vector<std::string_view> words(std::string_view line) {
  std::vector<std::string_view> w;
  std::size_t i = 0;
  while (i < line.size()) {
    while (i < line.size() && std::isspace(static_cast<unsigned char>(line[i]))) ++i;
    std::size_t j = i;
    while (j < line.size() && !std::isspace(static_cast<unsigned char>(line[j]))) ++j;
    if (j > i) w.push_back(line.substr(i, j - i));
    i = j;
  }
  return w;
}

// Lines of a text file, numbered from 1, without their line break.
template <typename Visit>
void forEachLine(const std::string& content, Visit&& visit) {
  std::size_t pos = 0, number = 0;
  while (pos < content.size()) {
    std::size_t eol = content.find('\n', pos);
    if (eol == std::string::npos) eol = content.size();
    std::string_view line(content.data() + pos, eol - pos);
    if (!line.empty() && line.back() == '\r') line.remove_suffix(1);
    if (!visit(++number, line)) return;
    pos = eol + 1;
  }
}

enum class NumberState { kOk, kNotFinite, kUnreadable };
NumberState parseNumber(std::string_view s, double& value) {
  if (!s.empty() && s.front() == '+') s.remove_prefix(1);
  const auto [ptr, ec] = std::from_chars(s.data(), s.data() + s.size(), value);
  if (ec != std::errc() || ptr != s.data() + s.size()) return NumberState::kUnreadable;
  return std::isfinite(value) ? NumberState::kOk : NumberState::kNotFinite;
}

// Checks the three coordinates words[first..first+2] of a text vertex; throws with `where` if bad.
void checkCoordinates(const std::vector<std::string_view>& w, std::size_t first, const std::string& where) {
  if (w.size() < first + 3) throw InputError(where + ": fewer than three coordinates");
  for (std::size_t k = first; k < first + 3; ++k) {
    double value = 0;
    switch (parseNumber(w[k], value)) {
      case NumberState::kOk: break;
      case NumberState::kNotFinite:
        throw InputError(where + ": coordinate '" + std::string(w[k]) + "' is not a finite number");
      case NumberState::kUnreadable:
        throw InputError(where + ": coordinate '" + std::string(w[k].substr(0, 40)) + "' is not a number");
    }
  }
}

// CGAL's readers only say yes or no. When they say no, these find the first problem so the message
// can name it; they follow the same rules as the CGAL readers they explain.
[[noreturn]] void explainAsciiStl(const std::string& content, const std::string& name, const std::string& failure) {
  std::size_t facet = 0, corners = 0;
  bool in_facet = false, ended = false;
  forEachLine(content, [&](std::size_t line, std::string_view text) {
    const auto w = words(text);
    if (w.empty()) return true;
    const std::string where = name + ": line " + std::to_string(line) + " (facet " + std::to_string(facet) + ")";
    if (w[0] == "facet") {
      in_facet = true;
      corners = 0;
    } else if (w[0] == "vertex") {
      checkCoordinates(w, 1, where + ", vertex " + std::to_string(corners));
      ++corners;
    } else if (w[0] == "endfacet") {
      if (corners != 3)
        throw InputError(where + ": the facet has " + std::to_string(corners) +
                         " vertices (STL facets are triangles)");
      in_facet = false;
      ++facet;
    } else if (w[0] == "endsolid") {
      ended = true;
    }
    return true;
  });
  if (in_facet) throw InputError(name + ": the file ends inside facet " + std::to_string(facet) + " (truncated)");
  if (!ended) throw InputError(name + ": starts with 'solid' but has no 'endsolid' line (truncated, or not an STL file)");
  if (facet == 0) throw InputError(name + ": the file contains no triangles");
  throw InputError(name + ": not a valid ASCII STL file (CGAL's reader rejected it" +
                   (failure.empty() ? std::string(")") : ": " + failure + ")"));
}

[[noreturn]] void explainObj(const std::string& content, const std::string& name, const std::string& failure) {
  if (!looksLikeText(content)) throw InputError(name + ": not a text file (OBJ files are text; not an OBJ file?)");
  // The statements CGAL::IO::read_OBJ accepts (and ignores, apart from v and f).
  static const char* const known[] = {
      "v",     "vt",      "vn",    "f",      "vp",       "bevel",  "lod",    "ctech",     "c_interp", "usemap",
      "usemtl", "stech",  "d_interp", "mtllib", "shadow_obj", "trace_obj", "o", "g", "s", "p", "cstype", "deg",
      "step",  "bmat",    "con",   "curv",   "curv2",    "surf",   "parm",   "trim",      "hole",     "scrv",
      "sp",    "end",     "surf_1", "q0_1",  "q1_1",     "curv2d_1", "surf_2", "q0_2",    "q1_2",     "curv2d_2",
      "bsp",   "bzp",     "cdc",   "cdp",    "res"};
  std::size_t vertices = 0, faces = 0;
  struct FaceRef {
    std::size_t line, face;
    int64_t index;  // 1-based, relative references resolved
  };
  std::vector<FaceRef> face_refs;
  forEachLine(content, [&](std::size_t line, std::string_view text) {
    const auto w = words(text);
    if (w.empty() || w[0].front() == '#') return true;
    const std::string where = name + ": line " + std::to_string(line);
    if (w[0] == "v") {
      checkCoordinates(w, 1, where + " (vertex " + std::to_string(vertices + 1) + ")");
      ++vertices;
    } else if (w[0] == "f") {
      ++faces;
      for (std::size_t k = 1; k < w.size(); ++k) {
        // "i", "i/t", "i//n" or "i/t/n"; a negative i counts back from the last vertex so far.
        const std::string_view token = w[k].substr(0, w[k].find('/'));
        int64_t index = 0;
        const auto [ptr, ec] = std::from_chars(token.data(), token.data() + token.size(), index);
        if (ec != std::errc() || ptr != token.data() + token.size() || index == 0)
          throw InputError(where + " (face " + std::to_string(faces) + "): '" + std::string(w[k].substr(0, 40)) +
                           "' is not a vertex reference");
        face_refs.push_back({line, faces, index < 0 ? static_cast<int64_t>(vertices) + index + 1 : index});
      }
    } else if (std::none_of(std::begin(known), std::end(known), [&](const char* k) { return w[0] == k; })) {
      throw InputError(where + ": unrecognized OBJ statement '" + std::string(w[0].substr(0, 40)) +
                       "' (not an OBJ file?)");
    }
    return true;
  });
  if (vertices == 0) throw InputError(name + ": no vertices ('v' lines) found (not an OBJ file?)");
  if (faces == 0) throw InputError(name + ": no faces ('f' lines) found (a point cloud, not a mesh)");
  for (const FaceRef& ref : face_refs)
    if (ref.index < 1 || static_cast<uint64_t>(ref.index) > vertices)
      throw InputError(name + ": line " + std::to_string(ref.line) + ": face " + std::to_string(ref.face) +
                       " uses vertex " + std::to_string(ref.index) + ", but the file has only " +
                       std::to_string(vertices) + " vertices (OBJ counts from 1)");
  throw InputError(name + ": not a valid OBJ file (CGAL's reader rejected it" +
                   (failure.empty() ? std::string(")") : ": " + failure + ")"));
}

// Non-empty lines of an OFF file with '#' comments removed.
std::vector<std::pair<std::size_t, std::vector<std::string_view>>> offLines(const std::string& content) {
  std::vector<std::pair<std::size_t, std::vector<std::string_view>>> lines;
  forEachLine(content, [&](std::size_t line, std::string_view text) {
    const std::size_t hash = text.find('#');
    if (hash != std::string_view::npos) text = text.substr(0, hash);
    auto w = words(text);
    if (!w.empty()) lines.emplace_back(line, std::move(w));
    return true;
  });
  return lines;
}

struct OffCounts {
  uint64_t vertices = 0, faces = 0;
  std::size_t next_line = 0;  // index into offLines of the first vertex
  bool binary = false;
};

// The OFF header: a keyword ending in "OFF" (OFF, COFF, NOFF, STOFF, ...), then the counts, on the
// same line or the next.
OffCounts parseOffHeader(const std::vector<std::pair<std::size_t, std::vector<std::string_view>>>& lines,
                         const std::string& name) {
  OffCounts c;
  if (lines.empty() || lines[0].second[0].size() < 3 ||
      lines[0].second[0].substr(lines[0].second[0].size() - 3) != "OFF")
    throw InputError(name + ": does not start with an OFF header (not an OFF file?)");
  c.binary = lines[0].second.size() > 1 && lines[0].second[1] == "BINARY";
  std::vector<std::string_view> counts(lines[0].second.begin() + 1, lines[0].second.end());
  c.next_line = 1;
  if (c.binary) return c;
  if (counts.empty() && lines.size() > 1) {
    counts = lines[1].second;
    c.next_line = 2;
  }
  auto number = [&](std::size_t k, uint64_t& out) {
    if (k >= counts.size()) return false;
    const auto [ptr, ec] = std::from_chars(counts[k].data(), counts[k].data() + counts[k].size(), out);
    return ec == std::errc() && ptr == counts[k].data() + counts[k].size();
  };
  if (!number(0, c.vertices) || !number(1, c.faces))
    throw InputError(name + ": cannot read the vertex and face counts after the OFF keyword");
  return c;
}

[[noreturn]] void explainOff(const std::string& content, const std::string& name, const std::string& failure) {
  if (!looksLikeText(content) && content.compare(0, 3, "OFF") != 0)
    throw InputError(name + ": not a text file and no OFF header (not an OFF file?)");
  const auto lines = offLines(content);
  const OffCounts c = parseOffHeader(lines, name);
  if (!c.binary) {
    std::size_t k = c.next_line;
    for (uint64_t v = 0; v < c.vertices; ++v, ++k) {
      if (k >= lines.size())
        throw InputError(name + ": the file ends after " + std::to_string(v) + " of " + std::to_string(c.vertices) +
                         " vertices (truncated)");
      checkCoordinates(lines[k].second, 0,
                       name + ": line " + std::to_string(lines[k].first) + " (vertex " + std::to_string(v) + ")");
    }
    for (uint64_t f = 0; f < c.faces; ++f, ++k) {
      if (k >= lines.size())
        throw InputError(name + ": the file ends after " + std::to_string(f) + " of " + std::to_string(c.faces) +
                         " faces (truncated)");
      const auto& w = lines[k].second;
      const std::string where = name + ": line " + std::to_string(lines[k].first) + " (face " + std::to_string(f) + ")";
      int64_t n = 0;
      const auto [ptr, ec] = std::from_chars(w[0].data(), w[0].data() + w[0].size(), n);
      if (ec != std::errc() || ptr != w[0].data() + w[0].size() || n < 1)
        throw InputError(where + ": '" + std::string(w[0].substr(0, 40)) + "' is not a vertex count");
      if (static_cast<int64_t>(w.size()) < n + 1)
        throw InputError(where + ": " + std::to_string(n) + " vertices announced, " + std::to_string(w.size() - 1) +
                         " given");
      for (int64_t j = 1; j <= n; ++j) {
        int64_t index = -1;
        const auto [p2, e2] = std::from_chars(w[j].data(), w[j].data() + w[j].size(), index);
        if (e2 != std::errc() || p2 != w[j].data() + w[j].size())
          throw InputError(where + ": '" + std::string(w[j].substr(0, 40)) + "' is not a vertex index");
        if (index < 0 || static_cast<uint64_t>(index) >= c.vertices)
          throw InputError(where + ": uses vertex index " + std::to_string(index) + ", but the file has only " +
                           std::to_string(c.vertices) + " vertices");
      }
    }
  }
  throw InputError(name + ": not a valid OFF file (CGAL's reader rejected it" +
                   (failure.empty() ? std::string(")") : ": " + failure + ")"));
}

RawMesh fromCgal(detail::CgalSoup&& soup, const std::string& format) {
  RawMesh raw;
  raw.format = format;
  raw.points = std::move(soup.points);
  for (const auto& polygon : soup.polygons) {
    // CGAL's OBJ reader turns a relative index that reaches before the first vertex into a huge
    // size_t; saturate it so the range check below reports it instead of wrapping to a valid index.
    for (std::size_t i : polygon)
      raw.polygon_indices.push_back(i > static_cast<std::size_t>(INT64_MAX) ? -1 : static_cast<int64_t>(i));
    raw.polygon_offsets.push_back(static_cast<uint32_t>(raw.polygon_indices.size()));
  }
  return raw;
}

// Binary STL by hand: CGAL's reader picks ASCII or binary from the header text (so a binary header
// starting with "solid" sends it down the wrong path), merges corners through a std::map that NaN
// coordinates break (a NaN corner can silently merge with a real one), and cannot report expected
// vs actual size for a truncated file.
RawMesh readBinaryStl(const std::string& content, uint32_t facets, const std::string& name) {
  RawMesh raw;
  raw.format = "binary STL";
  raw.points.reserve(3 * std::size_t(facets));
  raw.polygon_indices.reserve(3 * std::size_t(facets));
  raw.polygon_offsets.reserve(std::size_t(facets) + 1);
  auto readFloat = [&](std::size_t offset) {
    std::array<char, 4> bytes;
    std::memcpy(bytes.data(), content.data() + offset, 4);
    if constexpr (std::endian::native == std::endian::big) std::reverse(bytes.begin(), bytes.end());
    return static_cast<double>(std::bit_cast<float>(bytes));
  };
  for (uint32_t f = 0; f < facets; ++f) {
    const std::size_t record = 84 + 50 * std::size_t(f);
    for (int c = 0; c < 3; ++c) {
      const std::size_t at = record + 12 + 12 * c;  // after the facet normal, which castforge recomputes
      const Eigen::Vector3d p(readFloat(at), readFloat(at + 4), readFloat(at + 8));
      if (!p.allFinite()) {
        std::ostringstream s;
        s << name << ": facet " << f << ": vertex " << c << " has a non-finite coordinate (" << p.x() << ", "
          << p.y() << ", " << p.z() << ")";
        throw InputError(s.str());
      }
      raw.polygon_indices.push_back(static_cast<int64_t>(raw.points.size()));
      raw.points.push_back(p);
    }
    raw.polygon_offsets.push_back(static_cast<uint32_t>(raw.polygon_indices.size()));
  }
  return raw;
}

RawMesh readStl(const std::string& content, const std::string& name) {
  const std::size_t size = content.size();
  uint32_t facets = 0;
  if (size >= 84) {
    std::array<char, 4> bytes;
    std::memcpy(bytes.data(), content.data() + 80, 4);
    if constexpr (std::endian::native == std::endian::big) std::reverse(bytes.begin(), bytes.end());
    facets = std::bit_cast<uint32_t>(bytes);
    // The size rule, not the header text, decides: real binary files start with "solid" or "COLOR=".
    if (size == 84 + 50 * uint64_t(facets)) return readBinaryStl(content, facets, name);
  }
  const std::size_t first = content.find_first_not_of(" \t\r\n\f\v");
  const bool solid = first != std::string::npos && content.compare(first, 5, "solid") == 0;
  const bool text = looksLikeText(content);
  if (!solid || !text) {
    if (size < 84)
      throw InputError(name + ": only " + std::to_string(size) +
                       " bytes: too short for a binary STL (at least 84) and not an ASCII STL (" +
                       (solid ? "not text" : "does not start with 'solid'") + ")");
    if (text)
      throw InputError(name + ": a text file that does not start with 'solid' (so not an ASCII STL), and its " +
                       std::to_string(size) + " bytes fit no binary STL either (not an STL file?)");
    throw InputError(name + ": binary STL size mismatch: header says " + std::to_string(facets) + " facets, so " +
                     std::to_string(84 + 50 * uint64_t(facets)) + " bytes are expected, but the file has " +
                     std::to_string(size) + " bytes (truncated, or not an STL file)");
  }
  detail::CgalSoup soup;
  std::string failure;
  // CGAL falls back to its binary parser when the ASCII one fails, and that one calls a short file
  // an empty success; so an empty result is explained too.
  if (!detail::cgalReadSoup(detail::CgalFormat::kAsciiStl, content, soup, failure) || soup.polygons.empty())
    explainAsciiStl(content, name, failure);
  // CGAL's ASCII reader merges equal corners on the fly. Expand them back to one vertex per corner,
  // as in the file, so ASCII and binary STL take the same path through the merge step of repair and
  // report the same counts.
  RawMesh raw;
  raw.format = "ASCII STL";
  raw.points.reserve(3 * soup.polygons.size());
  for (const auto& polygon : soup.polygons) {
    for (std::size_t i : polygon) {
      raw.polygon_indices.push_back(static_cast<int64_t>(raw.points.size()));
      raw.points.push_back(soup.points[i]);
    }
    raw.polygon_offsets.push_back(static_cast<uint32_t>(raw.polygon_indices.size()));
  }
  return raw;
}

/// The face lines' vertex indices, checked before CGAL reads them: CGAL reads index 0 (OBJ counts
/// from 1) and an index too large for 64 bits as other, misleading errors.
void checkObjFaceIndices(const std::string& content, const std::string& name) {
  std::istringstream in(content);
  std::string line;
  std::size_t number = 0;
  while (std::getline(in, line)) {
    ++number;
    if (line.size() < 2 || line[0] != 'f' || (line[1] != ' ' && line[1] != '\t')) continue;
    std::istringstream words(line.substr(2));
    std::string word;
    while (words >> word) {
      const std::string index = word.substr(0, word.find('/'));
      const std::string digits = index.substr(!index.empty() && (index[0] == '-' || index[0] == '+') ? 1 : 0);
      if (digits.empty() || digits.find_first_not_of("0123456789") != std::string::npos) continue;  // CGAL reports it
      const std::string where = name + ": line " + std::to_string(number);
      if (digits.size() > 18)
        throw InputError(where + ": vertex index '" + index.substr(0, 40) + "' is far beyond any vertex count");
      if (std::stoll(digits) == 0)
        throw InputError(where + ": vertex index 0 (OBJ indices start at 1; negative ones count back from the last vertex)");
    }
  }
}

RawMesh readObj(const std::string& content, const std::string& name) {
  checkObjFaceIndices(content, name);
  detail::CgalSoup soup;
  std::string failure;
  if (!detail::cgalReadSoup(detail::CgalFormat::kObj, content, soup, failure)) explainObj(content, name, failure);
  return fromCgal(std::move(soup), "OBJ");
}

RawMesh readOff(const std::string& content, const std::string& name) {
  if (looksLikeText(content)) {
    // CGAL allocates the header's counts up front; refuse counts the file cannot hold.
    const OffCounts c = parseOffHeader(offLines(content), name);
    // At least "0 0 0\n" per vertex and "3 0 1 2\n" per face; in double so huge counts cannot wrap.
    if (!c.binary && 6.0 * double(c.vertices) + 8.0 * double(c.faces) > double(content.size()) + 8)
      throw InputError(name + ": the OFF header declares " + std::to_string(c.vertices) + " vertices and " +
                       std::to_string(c.faces) + " faces, more than a file of " + std::to_string(content.size()) +
                       " bytes can hold (truncated?)");
  }
  detail::CgalSoup soup;
  std::string failure;
  if (!detail::cgalReadSoup(detail::CgalFormat::kOff, content, soup, failure)) explainOff(content, name, failure);
  return fromCgal(std::move(soup), "OFF");
}

TriangleMesh toTriangles(RawMesh&& raw, const std::string& name, const ReadOptions& options, bool one_based,
                         ReadReport& report) {
  const std::size_t V = raw.points.size(), P = raw.polygonCount();
  report.format = raw.format;
  report.file_vertices = V;
  report.file_faces = P;
  for (std::size_t v = 0; v < V; ++v)
    if (!raw.points[v].allFinite()) {
      std::ostringstream s;
      s << name << ": vertex " << v + (one_based ? 1 : 0) << " has a non-finite coordinate (" << raw.points[v].x()
        << ", " << raw.points[v].y() << ", " << raw.points[v].z() << ")";
      throw InputError(s.str());
    }
  if (V >= kInvalid) throw InputError(name + ": " + std::to_string(V) + " vertices are more than castforge can index");

  TriangleMesh mesh;
  mesh.triangles.reserve(P);
  std::vector<uint32_t> source_polygon;  // per triangle, for the face properties
  source_polygon.reserve(P);
  for (std::size_t p = 0; p < P; ++p) {
    const uint32_t begin = raw.polygon_offsets[p], end = raw.polygon_offsets[p + 1];
    const std::size_t n = end - begin;
    const std::string where = name + ": face " + std::to_string(p + (one_based ? 1 : 0));
    if (n < 3) throw InputError(where + " has " + std::to_string(n) + " vertices (a face needs at least 3)");
    if (n > 3 && !options.triangulate_polygons)
      throw InputError(where + " has " + std::to_string(n) + " vertices; only triangles are accepted here");
    for (uint32_t k = begin; k < end; ++k) {
      const int64_t index = raw.polygon_indices[k];
      if (index < 0 || static_cast<uint64_t>(index) >= V)
        throw InputError(where + " uses vertex " +
                         (index < 0 ? std::string("before the first") : std::to_string(index + (one_based ? 1 : 0))) +
                         ", but the file has only " + std::to_string(V) + " vertices" +
                         (one_based ? " (OBJ counts from 1)" : ""));
    }
    auto at = [&](uint32_t k) { return static_cast<uint32_t>(raw.polygon_indices[begin + k]); };
    for (uint32_t k = 1; k + 1 < n; ++k) {
      mesh.triangles.push_back({at(0), at(k), at(k + 1)});
      source_polygon.push_back(static_cast<uint32_t>(p));
    }
    report.triangulated_polygons += n > 3;
  }
  if (mesh.triangles.empty()) throw InputError(name + ": the file contains no triangles");

  mesh.positions = std::move(raw.points);
  if (options.scale != 1.0)
    for (auto& p : mesh.positions) p *= options.scale;
  mesh.vertex_properties = std::move(raw.vertex_properties);
  for (auto& [property, values] : raw.face_properties) {
    std::vector<double>& out = mesh.face_properties[property];
    out.resize(mesh.triangles.size());
    for (std::size_t t = 0; t < out.size(); ++t) out[t] = values[source_polygon[t]];
  }

  const double diagonal = boundingBox(mesh).diagonal();
  if (options.refuse_tiny && diagonal < kMinMeshDiagonalMm) {
    std::ostringstream s;
    s << name << ": the mesh is only " << diagonal << " mm across (bounding-box diagonal";
    if (options.scale != 1.0) s << " after scaling by " << options.scale;
    s << "); castforge works in millimetres and refuses meshes under " << kMinMeshDiagonalMm
      << " mm: if the file is in metres, use --units m";
    throw InputError(s.str());
  }
  return mesh;
}

void appendNumber(std::string& out, double value) {
  char buf[32];
  const auto [ptr, ec] = std::to_chars(buf, buf + sizeof buf, value);
  (void)ec;
  out.append(buf, ptr);
}

template <typename T>
void appendBinary(std::string& out, T value) {
  auto bytes = std::bit_cast<std::array<char, sizeof(T)>>(value);
  if constexpr (std::endian::native == std::endian::big) std::reverse(bytes.begin(), bytes.end());
  out.append(bytes.data(), bytes.size());
}

void writeStl(std::ostream& os, const TriangleMesh& mesh, bool ascii) {
  std::string out;
  if (ascii) {
    out = "solid castforge\n";
    for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
      const Eigen::Vector3d n = faceNormal(mesh, f);
      out += "facet normal ";
      for (int k = 0; k < 3; ++k) {
        appendNumber(out, n[k]);
        out += k < 2 ? ' ' : '\n';
      }
      out += " outer loop\n";
      for (uint32_t v : mesh.triangles[f]) {
        out += "  vertex ";
        for (int k = 0; k < 3; ++k) {
          appendNumber(out, mesh.positions[v][k]);
          out += k < 2 ? ' ' : '\n';
        }
      }
      out += " endloop\nendfacet\n";
    }
    out += "endsolid castforge\n";
  } else {
    // The header must not start with "solid": many readers take such a file for ASCII.
    std::string header = "castforge binary STL, units mm";
    header.resize(80, ' ');
    out = header;
    CASTFORGE_ASSERT(mesh.faceCount() <= 0xFFFFFFFFu, "too many faces for binary STL");
    out.reserve(84 + 50 * mesh.faceCount());
    appendBinary(out, static_cast<uint32_t>(mesh.faceCount()));
    for (std::size_t f = 0; f < mesh.faceCount(); ++f) {
      const Eigen::Vector3d n = faceNormal(mesh, f);
      for (int k = 0; k < 3; ++k) appendBinary(out, static_cast<float>(n[k]));
      for (uint32_t v : mesh.triangles[f])
        for (int k = 0; k < 3; ++k) appendBinary(out, static_cast<float>(mesh.positions[v][k]));
      appendBinary(out, uint16_t{0});
    }
  }
  os.write(out.data(), static_cast<std::streamsize>(out.size()));
}

void writeObj(std::ostream& os, const TriangleMesh& mesh) {
  std::string out = "# written by castforge, units mm\n";
  for (const auto& p : mesh.positions) {
    out += "v ";
    for (int k = 0; k < 3; ++k) {
      appendNumber(out, p[k]);
      out += k < 2 ? ' ' : '\n';
    }
  }
  for (const auto& t : mesh.triangles)
    out += "f " + std::to_string(t[0] + 1) + " " + std::to_string(t[1] + 1) + " " + std::to_string(t[2] + 1) + "\n";
  os.write(out.data(), static_cast<std::streamsize>(out.size()));
}

}  // namespace

std::vector<std::string> ReadReport::messages() const {
  std::vector<std::string> m;
  std::string line = format + ": " + std::to_string(file_faces) + (format.find("STL") != std::string::npos ? " facets, " : " faces, ") +
                     std::to_string(file_vertices) + (format.find("STL") != std::string::npos ? " corners" : " vertices");
  m.push_back(line);
  if (triangulated_polygons)
    m.push_back("split " + std::to_string(triangulated_polygons) + " polygon" + (triangulated_polygons == 1 ? "" : "s") +
                " of more than three vertices into triangles");
  for (auto& r : repair.messages()) m.push_back(r);
  return m;
}

double unitScaleToMm(const std::string& units, const std::string& field) {
  if (units == "mm") return 1.0;
  if (units == "cm") return 10.0;
  if (units == "m") return 1000.0;
  if (units == "in") return 25.4;
  throw InputError(field + " = " + units + " must be mm, cm, m or in");
}

TriangleMesh readMesh(const std::filesystem::path& path, const ReadOptions& options, ReadReport* report) {
  const std::string name = path.string();
  const std::string ext = lowerExtension(path);
  std::error_code ec;
  if (std::filesystem::is_directory(path, ec)) throw InputError(name + ": is a folder, not a mesh file");
  if (ext.empty())
    throw InputError(name + ": the file name has no extension (castforge reads .stl, .obj, .off and .ply)");
  if (ext != ".stl" && ext != ".obj" && ext != ".off" && ext != ".ply")
    throw InputError(name + ": unknown mesh file extension '" + ext + "' (castforge reads .stl, .obj, .off and .ply)");
  if (!(options.scale > 0) || !std::isfinite(options.scale))
    throw InputError(name + ": the scale factor " + std::to_string(options.scale) + " must be a positive number");
  const std::string content = readWholeFile(path, name);
  RawMesh raw;
  if (ext == ".stl") raw = readStl(content, name);
  else if (ext == ".obj") raw = readObj(content, name);
  else if (ext == ".off") raw = readOff(content, name);
  else raw = detail::parsePly(content, name);

  ReadReport local;
  ReadReport& r = report ? *report : local;
  r = ReadReport{};
  TriangleMesh mesh = toTriangles(std::move(raw), name, options, ext == ".obj", r);
  if (options.merge_duplicate_vertices) {
    RepairOptions merge_only;
    merge_only.remove_degenerate_faces = false;
    merge_only.remove_duplicate_faces = false;
    merge_only.orient = false;
    merge_only.keep_largest_component = false;
    merge_only.remove_unused_vertices = false;
    r.repair = repairMesh(mesh, merge_only);
  }
  return mesh;
}

void writeMesh(const std::filesystem::path& path, const TriangleMesh& mesh, const WriteOptions& options) {
  const std::string name = path.string();
  const std::string ext = lowerExtension(path);
  if (ext != ".stl" && ext != ".obj" && ext != ".ply")
    throw InputError(name + ": cannot write '" + ext + "' files (castforge writes .stl, .ply and .obj)");
  requireValidMesh(mesh, name);
  writeFileAtomically(path, [&](std::ostream& os) {
    if (ext == ".stl") writeStl(os, mesh, options.ascii);
    else if (ext == ".obj") writeObj(os, mesh);
    else detail::writePly(os, mesh, {options.ascii, options.double_positions, options.double_properties}, name);
  });
}

}  // namespace castforge::mesh
