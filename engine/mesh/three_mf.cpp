#include "mesh/three_mf.h"

// lib3mf 1.8's plain C interface of its COM-style objects (namespace NMR): every object is an opaque
// handle released with lib3mf_release, every call returns an HRESULT-like code with the message
// behind lib3mf_getlasterror.
#include <Model/COM/NMR_DLLInterfaces.h>

#include <cstdint>
#include <fstream>
#include <limits>
#include <set>
#include <string>
#include <vector>

#include "core/atomic_file.h"
#include "core/content_id.h"
#include "core/error.h"
#include "mesh/mesh_repair.h"

namespace castforge::mesh {
namespace {

namespace fs = std::filesystem;

/// Owns one lib3mf handle.
class Handle {
 public:
  Handle() = default;
  Handle(const Handle&) = delete;
  Handle& operator=(const Handle&) = delete;
  ~Handle() {
    if (p_) NMR::lib3mf_release(p_);
  }
  NMR::PLib3MFBase* get() const { return p_; }
  NMR::PLib3MFBase** out() {
    if (p_) NMR::lib3mf_release(p_);
    p_ = nullptr;
    return &p_;
  }

 private:
  NMR::PLib3MFBase* p_ = nullptr;
};

/// Throws `E` with `what` and lib3mf's own message about `object` unless `result` is LIB3MF_OK.
template <class E = Error>
void check(LIB3MFRESULT result, NMR::PLib3MFBase* object, const std::string& what) {
  if (result == LIB3MF_OK) return;
  std::string message = what + " failed (lib3mf error " + std::to_string(result);
  DWORD code = 0;
  LPCSTR text = nullptr;
  if (object && NMR::lib3mf_getlasterror(object, &code, &text) == LIB3MF_OK && text && *text)
    message += ": " + std::string(text);
  throw E(message + ")");
}

double unitInMm(DWORD unit) {
  switch (unit) {
    case NMR::MODELUNIT_MICROMETER: return 1e-3;
    case NMR::MODELUNIT_MILLIMETER: return 1.0;
    case NMR::MODELUNIT_CENTIMETER: return 10.0;
    case NMR::MODELUNIT_INCH: return 25.4;
    case NMR::MODELUNIT_FOOT: return 304.8;
    case NMR::MODELUNIT_METER: return 1000.0;
    default: return 0.0;
  }
}

std::string objectName(NMR::PLib3MFBase* object, const std::string& context) {
  ULONG needed = 0;
  check<InputError>(NMR::lib3mf_object_getnameutf8(object, nullptr, 0, &needed), object, context + ": object name");
  std::vector<char> buffer(std::size_t(needed) + 1, '\0');
  check<InputError>(NMR::lib3mf_object_getnameutf8(object, buffer.data(), ULONG(buffer.size()), &needed), object,
                    context + ": object name");
  return std::string(buffer.data());
}

}  // namespace

void write3mf(const fs::path& path, const std::vector<std::pair<std::string, const TriangleMesh*>>& objects) {
  const std::string name = path.string();
  if (path.extension() != ".3mf" && path.extension() != ".3MF")
    throw InputError(name + ": a 3MF file needs the extension .3mf");
  if (objects.empty()) throw InputError(name + ": no objects to write");
  std::set<std::string> names;
  for (std::size_t i = 0; i < objects.size(); ++i) {
    const auto& [object_name, mesh] = objects[i];
    const std::string context = name + ": object " + std::to_string(i) + " ('" + object_name + "')";
    if (object_name.empty()) throw InputError(name + ": object " + std::to_string(i) + " has an empty name");
    if (!names.insert(object_name).second) throw InputError(context + ": the name is used twice");
    if (!mesh) throw InputError(context + ": no mesh (null pointer)");
    if (mesh->empty()) throw InputError(context + ": the mesh has no triangles");
    if (mesh->vertexCount() > std::size_t(std::numeric_limits<int32_t>::max()) ||
        mesh->faceCount() > std::size_t(std::numeric_limits<int32_t>::max()))
      throw InputError(context + ": more than 2^31 vertices or triangles");
    requireValidMesh(*mesh, context);
  }
  // Checked here, before any work, so the message names the folder rather than lib3mf's or the
  // atomic writer's failure.
  const fs::path folder = path.parent_path();
  if (!folder.empty() && !fs::is_directory(folder))
    throw InputError(name + ": the output folder " + folder.string() + " does not exist");

  Handle model;
  check(NMR::lib3mf_createmodel(model.out()), nullptr, name + ": creating the 3MF model");
  check(NMR::lib3mf_model_setunit(model.get(), NMR::MODELUNIT_MILLIMETER), model.get(), name + ": setting the unit");
  // Identifiers from the content (core/content_id.h): the same meshes give the same package, byte for
  // byte; lib3mf would draw random p:UUIDs.
  ContentHash build_hash;
  for (const auto& [object_name, mesh] : objects) {
    const std::string context = name + ": object '" + object_name + "'";
    std::vector<NMR::MODELMESHVERTEX> vertices(mesh->vertexCount());
    for (std::size_t v = 0; v < vertices.size(); ++v)
      for (int k = 0; k < 3; ++k) vertices[v].m_fPosition[k] = float(mesh->positions[v][k]);
    std::vector<NMR::MODELMESHTRIANGLE> triangles(mesh->faceCount());
    for (std::size_t f = 0; f < triangles.size(); ++f)
      for (int k = 0; k < 3; ++k) triangles[f].m_nIndices[k] = DWORD(mesh->triangles[f][std::size_t(k)]);
    Handle object;
    check(NMR::lib3mf_model_addmeshobject(model.get(), object.out()), model.get(), context + ": adding the mesh");
    check(NMR::lib3mf_object_setnameutf8(object.get(), object_name.c_str()), object.get(), context + ": naming");
    check(NMR::lib3mf_meshobject_setgeometry(object.get(), vertices.data(), DWORD(vertices.size()), triangles.data(),
                                             DWORD(triangles.size())),
          object.get(), context + ": setting the geometry");
    ContentHash object_hash;
    object_hash.add(object_name)
        .add(vertices.data(), vertices.size() * sizeof(NMR::MODELMESHVERTEX))
        .add(triangles.data(), triangles.size() * sizeof(NMR::MODELMESHTRIANGLE));
    const std::string object_uuid = object_hash.uuid();
    check(NMR::lib3mf_object_setuuidutf8(object.get(), object_uuid.c_str()), object.get(), context + ": its UUID");
    Handle item;
    check(NMR::lib3mf_model_addbuilditem(model.get(), object.get(), nullptr, item.out()), model.get(),
          context + ": adding the build item");
    const std::string item_uuid = ContentHash(object_hash).add("build item").uuid();
    check(NMR::lib3mf_builditem_setuuidutf8(item.get(), item_uuid.c_str()), item.get(), context + ": its build item's UUID");
    build_hash.add(object_uuid);
  }
  const std::string build_uuid = build_hash.add("build").uuid();
  check(NMR::lib3mf_model_setbuilduuidutf8(model.get(), build_uuid.c_str()), model.get(), name + ": the build's UUID");
  // lib3mf writes the zip package to memory; the bytes then go through the atomic writer, so a
  // failure never leaves a partial .3mf behind.
  Handle writer;
  check(NMR::lib3mf_model_querywriter(model.get(), "3mf", writer.out()), model.get(), name + ": creating the writer");
  ULONG64 size = 0;
  check(NMR::lib3mf_writer_getstreamsize(writer.get(), &size), writer.get(), name + ": sizing the 3MF package");
  std::vector<BYTE> bytes(size);
  check(NMR::lib3mf_writer_writetobuffer(writer.get(), bytes.data(), size), writer.get(),
        name + ": writing the 3MF package");
  writeFileAtomically(path, [&](std::ostream& os) {
    os.write(reinterpret_cast<const char*>(bytes.data()), std::streamsize(bytes.size()));
  });
}

std::vector<NamedMesh> read3mf(const fs::path& path) {
  const std::string name = path.string();
  if (!fs::is_regular_file(path)) throw InputError(name + ": no such file");
  Handle model;
  check(NMR::lib3mf_createmodel(model.out()), nullptr, name + ": creating the 3MF model");
  {
    Handle reader;
    check(NMR::lib3mf_model_queryreader(model.get(), "3mf", reader.out()), model.get(), name + ": creating the reader");
    check<InputError>(NMR::lib3mf_reader_readfromfileutf8(reader.get(), name.c_str()), reader.get(),
                      name + ": reading the 3MF file");
  }
  DWORD unit = 0;
  check(NMR::lib3mf_model_getunit(model.get(), &unit), model.get(), name + ": reading the unit");
  const double scale = unitInMm(unit);
  if (scale == 0) throw InputError(name + ": unknown model unit " + std::to_string(unit));

  std::vector<NamedMesh> result;
  Handle items;
  check(NMR::lib3mf_model_getbuilditems(model.get(), items.out()), model.get(), name + ": listing the build items");
  for (;;) {
    BOOL has_next = false;
    check(NMR::lib3mf_builditemiterator_movenext(items.get(), &has_next), items.get(), name + ": build items");
    if (!has_next) break;
    const std::string context = name + ": build item " + std::to_string(result.size());
    Handle item, object;
    check(NMR::lib3mf_builditemiterator_getcurrent(items.get(), item.out()), items.get(), context);
    check(NMR::lib3mf_builditem_getobjectresource(item.get(), object.out()), item.get(), context + ": its object");
    BOOL is_mesh = false;
    check(NMR::lib3mf_object_ismeshobject(object.get(), &is_mesh), object.get(), context);
    if (!is_mesh) throw InputError(context + " is not a mesh object (3MF components are not supported)");
    // 3MF's transform maps object to build coordinates as p' = M p + t with M = fields[0..2][0..2]
    // and t = fields[0..2][3].
    Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
    Eigen::Vector3d t = Eigen::Vector3d::Zero();
    BOOL has_transform = false;
    check(NMR::lib3mf_builditem_hasobjecttransform(item.get(), &has_transform), item.get(), context);
    if (has_transform) {
      NMR::MODELTRANSFORM transform;
      check(NMR::lib3mf_builditem_getobjecttransform(item.get(), &transform), item.get(), context + ": transform");
      for (int i = 0; i < 3; ++i) {
        for (int j = 0; j < 3; ++j) m(i, j) = transform.m_fFields[i][j];
        t[i] = transform.m_fFields[i][3];
      }
    }
    NamedMesh named;
    named.name = objectName(object.get(), context);
    DWORD vertex_count = 0, triangle_count = 0;
    check(NMR::lib3mf_meshobject_getvertexcount(object.get(), &vertex_count), object.get(), context);
    check(NMR::lib3mf_meshobject_gettrianglecount(object.get(), &triangle_count), object.get(), context);
    std::vector<NMR::MODELMESHVERTEX> vertices(vertex_count);
    std::vector<NMR::MODELMESHTRIANGLE> triangles(triangle_count);
    if (vertex_count > 0)
      check(NMR::lib3mf_meshobject_getvertices(object.get(), vertices.data(), vertex_count, nullptr), object.get(),
            context + ": vertices");
    if (triangle_count > 0)
      check(NMR::lib3mf_meshobject_gettriangleindices(object.get(), triangles.data(), triangle_count, nullptr),
            object.get(), context + ": triangles");
    named.mesh.positions.resize(vertex_count);
    for (DWORD v = 0; v < vertex_count; ++v) {
      const Eigen::Vector3d p(vertices[v].m_fPosition[0], vertices[v].m_fPosition[1], vertices[v].m_fPosition[2]);
      named.mesh.positions[v] = scale * (m * p + t);
    }
    named.mesh.triangles.resize(triangle_count);
    for (DWORD f = 0; f < triangle_count; ++f)
      for (int k = 0; k < 3; ++k) {
        const DWORD index = triangles[f].m_nIndices[k];
        if (index >= vertex_count)
          throw InputError(context + ": triangle " + std::to_string(f) + " uses vertex " + std::to_string(index) +
                           " of " + std::to_string(vertex_count));
        named.mesh.triangles[f][std::size_t(k)] = uint32_t(index);
      }
    result.push_back(std::move(named));
  }
  return result;
}

}  // namespace castforge::mesh
