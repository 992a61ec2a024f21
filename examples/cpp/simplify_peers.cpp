// simplify_peers: the C++ peers of benches/simplify_vs_peers.rs (issue 4, "Performance").
//
//   simplify_peers INPUT.obj --faces N [--runs N] [--out DIR] [--tools cgal_gh,openmesh_qnf]
//
// Reads a triangle mesh from an OBJ file (`v` and `f` lines only; polygons fan-triangulated,
// `f a/b/c` and negative indices accepted), then simplifies it to N faces with
//
//   cgal_gh       CGAL Surface_mesh_simplification::edge_collapse on a Surface_mesh
//                 (Simple_cartesian<double>), GarlandHeckbert_plane_policies for cost and
//                 placement, stopped at N faces;
//   openmesh_qnf  OpenMesh DecimaterT on a TriMesh_ArrayKernelT<> with ModQuadric (priority,
//                 no error bound) and ModNormalFlipping (90 degrees, its default),
//                 decimate_to_faces(0, N), then garbage_collection().
//
// Each tool runs --runs times (default 3) on a fresh copy of the input mesh; the copy is made
// before the clock starts, so the time covers the simplification only (policy/decimater set-up
// included, I/O and mesh construction excluded). The last run's result is written as
// DIR/<tool>.obj (default DIR: the current directory) and one JSON line per tool goes to
// stdout:
//
//   {"tool":"cgal_gh","library":"CGAL 5.5.1","seconds":[...],"vertices":V,"triangles":T,"obj":"DIR/cgal_gh.obj"}
//
// Diagnostics go to stderr; any failure exits non-zero.
//
// CGAL 5.5 ships only the edge-count Count_stop_predicate (Face_count_stop_predicate arrived
// in 5.6), so the face-count stop is the small predicate below: stop once the mesh has at most
// N faces, which is the test 5.6's predicate makes. On a closed mesh it stops at exactly the
// same collapse as Count_stop_predicate(3N/2 + 1).

#include <CGAL/Simple_cartesian.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/GarlandHeckbert_plane_policies.h>
#include <CGAL/Surface_mesh_simplification/edge_collapse.h>
#include <CGAL/version.h>

#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Core/System/config.h>
#include <OpenMesh/Tools/Decimater/DecimaterT.hh>
#include <OpenMesh/Tools/Decimater/ModNormalFlippingT.hh>
#include <OpenMesh/Tools/Decimater/ModQuadricT.hh>

#include <array>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <functional>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

namespace {

struct TriangleSoup {
  std::vector<std::array<double, 3>> positions;
  std::vector<std::array<std::size_t, 3>> triangles;
};

// Minimal OBJ reader: `v x y z` and `f i j k ...` (1-based, negative = relative, `i/t/n`).
TriangleSoup read_obj(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::runtime_error(path + ": cannot open");
  TriangleSoup soup;
  std::string line;
  std::size_t line_no = 0;
  std::vector<std::size_t> face;
  while (std::getline(in, line)) {
    ++line_no;
    std::istringstream ls(line);
    std::string tag;
    if (!(ls >> tag)) continue;
    if (tag == "v") {
      std::array<double, 3> p{};
      if (!(ls >> p[0] >> p[1] >> p[2]))
        throw std::runtime_error(path + ": line " + std::to_string(line_no) + ": bad vertex");
      soup.positions.push_back(p);
    } else if (tag == "f") {
      face.clear();
      std::string tok;
      while (ls >> tok) {
        long long i = 0;
        try {
          i = std::stoll(tok.substr(0, tok.find('/')));
        } catch (const std::exception&) {
          throw std::runtime_error(path + ": line " + std::to_string(line_no) + ": bad index '" + tok + "'");
        }
        long long n = static_cast<long long>(soup.positions.size());
        long long idx = i > 0 ? i - 1 : n + i;
        if (i == 0 || idx < 0 || idx >= n)
          throw std::runtime_error(path + ": line " + std::to_string(line_no) + ": index out of range");
        face.push_back(static_cast<std::size_t>(idx));
      }
      if (face.size() < 3)
        throw std::runtime_error(path + ": line " + std::to_string(line_no) + ": face with fewer than 3 vertices");
      for (std::size_t k = 1; k + 1 < face.size(); ++k) soup.triangles.push_back({face[0], face[k], face[k + 1]});
    }
  }
  return soup;
}

void write_obj(const std::string& path, const TriangleSoup& soup) {
  FILE* f = std::fopen(path.c_str(), "w");
  if (!f) throw std::runtime_error(path + ": cannot write");
  for (const auto& p : soup.positions) std::fprintf(f, "v %.17g %.17g %.17g\n", p[0], p[1], p[2]);
  for (const auto& t : soup.triangles) std::fprintf(f, "f %zu %zu %zu\n", t[0] + 1, t[1] + 1, t[2] + 1);
  if (std::fclose(f) != 0) throw std::runtime_error(path + ": write failed");
}

double seconds_of(const std::function<void()>& f) {
  auto start = std::chrono::steady_clock::now();
  f();
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
}

// ---------------------------------------------------------------------------------------------
// CGAL
// ---------------------------------------------------------------------------------------------
using Kernel = CGAL::Simple_cartesian<double>;
using SurfaceMesh = CGAL::Surface_mesh<Kernel::Point_3>;
namespace SMS = CGAL::Surface_mesh_simplification;

// Stops once the mesh has at most `target` faces (as CGAL 5.6's Face_count_stop_predicate).
// Surface_mesh::number_of_faces(), not BGL's num_faces(): the latter counts removed faces too.
struct FaceCountStop {
  std::size_t target;
  template <typename F, typename Profile>
  bool operator()(const F& /*current_cost*/, const Profile& profile, std::size_t /*initial_edges*/,
                  std::size_t /*current_edges*/) const {
    return profile.surface_mesh().number_of_faces() <= target;
  }
};

SurfaceMesh to_cgal(const TriangleSoup& soup) {
  SurfaceMesh sm;
  std::vector<SurfaceMesh::Vertex_index> v;
  v.reserve(soup.positions.size());
  for (const auto& p : soup.positions) v.push_back(sm.add_vertex(Kernel::Point_3(p[0], p[1], p[2])));
  std::size_t rejected = 0;
  for (const auto& t : soup.triangles)
    if (sm.add_face(v[t[0]], v[t[1]], v[t[2]]) == SurfaceMesh::null_face()) ++rejected;
  if (rejected) std::cerr << "simplify_peers: CGAL rejected " << rejected << " non-manifold faces of the input\n";
  return sm;
}

TriangleSoup from_cgal(const SurfaceMesh& sm) {
  TriangleSoup soup;
  std::vector<std::size_t> index(sm.num_vertices(), 0);
  for (auto v : sm.vertices()) {
    index[v.idx()] = soup.positions.size();
    const auto& p = sm.point(v);
    soup.positions.push_back({p.x(), p.y(), p.z()});
  }
  for (auto f : sm.faces()) {
    std::array<std::size_t, 3> t{};
    std::size_t k = 0;
    for (auto v : CGAL::vertices_around_face(sm.halfedge(f), sm)) {
      if (k == 3) throw std::runtime_error("CGAL output has a non-triangle face");
      t[k++] = index[v.idx()];
    }
    soup.triangles.push_back(t);
  }
  return soup;
}

TriangleSoup run_cgal_gh(const TriangleSoup& input, std::size_t faces, int runs, std::vector<double>& seconds) {
  const SurfaceMesh base = to_cgal(input);
  SurfaceMesh result;
  for (int r = 0; r < runs; ++r) {
    SurfaceMesh sm = base;  // copied before the clock starts
    seconds.push_back(seconds_of([&] {
      SMS::GarlandHeckbert_plane_policies<SurfaceMesh, Kernel> gh(sm);
      SMS::edge_collapse(sm, FaceCountStop{faces},
                         CGAL::parameters::get_cost(gh.get_cost()).get_placement(gh.get_placement()));
    }));
    result = std::move(sm);
  }
  return from_cgal(result);
}

// ---------------------------------------------------------------------------------------------
// OpenMesh
// ---------------------------------------------------------------------------------------------
using OmMesh = OpenMesh::TriMesh_ArrayKernelT<>;

OmMesh to_openmesh(const TriangleSoup& soup) {
  OmMesh m;
  std::vector<OmMesh::VertexHandle> v;
  v.reserve(soup.positions.size());
  for (const auto& p : soup.positions)
    v.push_back(m.add_vertex(OmMesh::Point(static_cast<float>(p[0]), static_cast<float>(p[1]),
                                           static_cast<float>(p[2]))));
  std::size_t rejected = 0;
  for (const auto& t : soup.triangles)
    if (!m.add_face(v[t[0]], v[t[1]], v[t[2]]).is_valid()) ++rejected;
  if (rejected) std::cerr << "simplify_peers: OpenMesh rejected " << rejected << " complex faces of the input\n";
  return m;
}

TriangleSoup from_openmesh(const OmMesh& m) {
  TriangleSoup soup;
  for (auto v : m.vertices()) {
    const auto& p = m.point(v);
    soup.positions.push_back({p[0], p[1], p[2]});
  }
  for (auto f : m.faces()) {
    std::array<std::size_t, 3> t{};
    std::size_t k = 0;
    for (auto v : m.fv_range(f)) {
      if (k == 3) throw std::runtime_error("OpenMesh output has a non-triangle face");
      t[k++] = static_cast<std::size_t>(v.idx());
    }
    soup.triangles.push_back(t);
  }
  return soup;
}

TriangleSoup run_openmesh_qnf(const TriangleSoup& input, std::size_t faces, int runs, std::vector<double>& seconds) {
  const OmMesh base = to_openmesh(input);
  OmMesh result;
  for (int r = 0; r < runs; ++r) {
    OmMesh m = base;  // copied before the clock starts
    seconds.push_back(seconds_of([&] {
      m.request_face_normals();
      m.update_face_normals();
      OpenMesh::Decimater::DecimaterT<OmMesh> decimater(m);
      OpenMesh::Decimater::ModQuadricT<OmMesh>::Handle quadric;
      OpenMesh::Decimater::ModNormalFlippingT<OmMesh>::Handle flipping;
      decimater.add(quadric);
      decimater.add(flipping);
      decimater.module(quadric).unset_max_err();
      if (!decimater.initialize()) throw std::runtime_error("OpenMesh decimater failed to initialise");
      decimater.decimate_to_faces(0, faces);
      m.garbage_collection();
    }));
    result = m;
  }
  return from_openmesh(result);
}

// ---------------------------------------------------------------------------------------------

std::string json_escape(const std::string& s) {
  std::string out;
  for (char c : s) {
    if (c == '"' || c == '\\') {
      out += '\\';
      out += c;
    } else if (static_cast<unsigned char>(c) < 0x20) {
      char buf[8];
      std::snprintf(buf, sizeof buf, "\\u%04x", c);
      out += buf;
    } else {
      out += c;
    }
  }
  return out;
}

[[noreturn]] void usage() {
  std::cerr << "usage: simplify_peers INPUT.obj --faces N [--runs N] [--out DIR] [--tools cgal_gh,openmesh_qnf]\n";
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  std::string input, out_dir = ".", tools = "cgal_gh,openmesh_qnf";
  long long faces = -1, runs = 3;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage();
      return argv[++i];
    };
    try {
      if (a == "--faces") faces = std::stoll(value());
      else if (a == "--runs") runs = std::stoll(value());
      else if (a == "--out") out_dir = value();
      else if (a == "--tools") tools = value();
      else if (!a.empty() && a[0] == '-') usage();
      else if (input.empty()) input = a;
      else usage();
    } catch (const std::logic_error&) {
      usage();
    }
  }
  if (input.empty() || faces < 1 || runs < 1) usage();

  try {
    const TriangleSoup soup = read_obj(input);
    std::cerr << "simplify_peers: " << input << ": " << soup.positions.size() << " vertices, "
              << soup.triangles.size() << " triangles -> " << faces << " faces, " << runs << " runs\n";
    std::stringstream list(tools);
    std::string tool;
    while (std::getline(list, tool, ',')) {
      std::vector<double> seconds;
      TriangleSoup out;
      std::string library;
      if (tool == "cgal_gh") {
        out = run_cgal_gh(soup, static_cast<std::size_t>(faces), static_cast<int>(runs), seconds);
        library = std::string("CGAL ") + CGAL_VERSION_STR;
      } else if (tool == "openmesh_qnf") {
        out = run_openmesh_qnf(soup, static_cast<std::size_t>(faces), static_cast<int>(runs), seconds);
        library = "OpenMesh " + std::to_string(OM_GET_VER) + "." + std::to_string(OM_GET_MAJ);
      } else {
        std::cerr << "simplify_peers: unknown tool '" << tool << "' (cgal_gh, openmesh_qnf)\n";
        return 2;
      }
      const std::string obj = out_dir + "/" + tool + ".obj";
      write_obj(obj, out);
      std::ostringstream js;
      js.precision(9);
      js << "{\"tool\":\"" << tool << "\",\"library\":\"" << json_escape(library) << "\",\"seconds\":[";
      for (std::size_t k = 0; k < seconds.size(); ++k) js << (k ? "," : "") << seconds[k];
      js << "],\"vertices\":" << out.positions.size() << ",\"triangles\":" << out.triangles.size()
         << ",\"obj\":\"" << json_escape(obj) << "\"}";
      std::cout << js.str() << std::endl;
    }
  } catch (const std::exception& e) {
    std::cerr << "simplify_peers: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
