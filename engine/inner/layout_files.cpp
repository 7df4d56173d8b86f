#include "inner/layout_files.h"

#include <dl_dxf.h>

#include <cstdio>
#include <fstream>
#include <memory>

#include "core/error.h"

namespace castforge::inner {

namespace {
std::string number(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4f", v);
  return buf;
}
}  // namespace

void writeLayoutSvg(const Sheet& sheet, const std::filesystem::path& path) {
  std::ofstream os(path, std::ios::binary);
  if (!os) throw Error("cannot write " + path.string());
  const Eigen::Vector2d size = sheet.max - sheet.min;
  os << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n"
     << "<svg xmlns=\"http://www.w3.org/2000/svg\" version=\"1.1\" width=\"" << number(size.x()) << "mm\" height=\""
     << number(size.y()) << "mm\" viewBox=\"0 0 " << number(size.x()) << " " << number(size.y()) << "\">\n"
     << "<title>castforge inner layer: " << sheet.parts << " part(s), " << sheet.outlines.size() << " closed outlines, mm</title>\n"
     << "<g fill=\"none\" stroke=\"#d00000\" stroke-width=\"0.1\">\n";
  for (const Outline& o : sheet.outlines) {
    os << "<path class=\"" << (o.hole ? "hole" : "outline") << "\" d=\"";
    for (std::size_t i = 0; i < o.points.size(); ++i) {
      const Eigen::Vector2d p(o.points[i].x() - sheet.min.x(), sheet.max.y() - o.points[i].y());
      os << (i == 0 ? "M" : " L") << number(p.x()) << " " << number(p.y());
    }
    os << " Z\"/>\n";
  }
  os << "</g>\n</svg>\n";
  if (!os) throw Error("cannot write " + path.string());
}

void writeLayoutDxf(const Sheet& sheet, const std::filesystem::path& path) {
  DL_Dxf dxf;
  const DL_Codes::version version = DL_Codes::AC1009;  // R12
  std::unique_ptr<DL_WriterA> dw(dxf.out(path.string().c_str(), version));
  if (!dw) throw Error("cannot write " + path.string());
  dxf.writeHeader(*dw);
  dw->dxfString(9, "$INSUNITS");
  dw->dxfInt(70, 4);  // millimetres
  dw->sectionEnd();
  dw->sectionTables();
  dxf.writeVPort(*dw);
  dw->tableLinetypes(1);
  dxf.writeLinetype(*dw, DL_LinetypeData("CONTINUOUS", "Continuous", 0, 0, 0.0));
  dw->tableEnd();
  dw->tableLayers(2);
  dxf.writeLayer(*dw, DL_LayerData("0", 0), DL_Attributes("", 7, 0x00ffffff, 0, "CONTINUOUS"));
  dxf.writeLayer(*dw, DL_LayerData("CUT", 0), DL_Attributes("", 1, 0x00ff0000, 0, "CONTINUOUS"));
  dw->tableEnd();
  dw->tableStyle(1);
  dxf.writeStyle(*dw, DL_StyleData("Standard", 0, 0.0, 1.0, 0.0, 0, 2.5, "txt", ""));
  dw->tableEnd();
  dxf.writeView(*dw);
  dxf.writeUcs(*dw);
  dw->tableAppid(1);
  dxf.writeAppid(*dw, "ACAD");
  dw->tableEnd();
  dw->sectionEnd();
  dw->sectionBlocks();
  dw->sectionEnd();
  dw->sectionEntities();
  const DL_Attributes attributes("CUT", 256, -1, -1, "BYLAYER");
  for (const Outline& o : sheet.outlines) {
    dxf.writePolyline(*dw, DL_PolylineData(int(o.points.size()), 0, 0, DL_CLOSED_PLINE), attributes);
    for (const auto& p : o.points) dxf.writeVertex(*dw, DL_VertexData(p.x() - sheet.min.x(), p.y() - sheet.min.y(), 0.0, 0.0));
    dxf.writePolylineEnd(*dw);
  }
  dw->sectionEnd();
  dw->dxfEOF();
  dw->close();
}

}  // namespace castforge::inner
