// openmesh_layered: layermesh's injective control mesh and parameterisation of an OpenMesh scan,
// through include/layermesh.hpp (docs/cpp.md walks through it with its output).
//
//   openmesh_layered [SCAN] [--faces N] [--out DIR] [--handover-vertices N] [--handover-runs N]
//                    [--handover-only]
//
//   1. reads SCAN (default horse.ply from the data directory) with OpenMesh's IO into a
//      TriMesh_ArrayKernelT<> and hands its points to lm_mesh_create by pointer and stride
//      (mesh.points(), sizeof(Point)): no copy loop; the triangles are gathered from the face
//      circulators (OpenMesh stores no index array);
//   2. lm::simplify_injective to N faces (default 1000): the control mesh and the
//      parameterisation of every scan vertex;
//   3. writes the control back as an OpenMesh TriMesh (layermesh copies the positions straight
//      into the TriMesh's point array) and stores each scan vertex's (control face handle,
//      alpha, beta, d) as OpenMesh vertex properties "lm:face", "lm:alpha", "lm:beta", "lm:d"
//      (alpha, beta and d written by lm_param_copy into the properties' own storage);
//   4. checks with OpenMesh's tools that the control is manifold (add_face accepted every
//      triangle, MeshCheckerT, is_manifold on every vertex, no boundary) and keeps the scan's
//      genus (Euler characteristic, boundary loops and components counted on both TriMeshes);
//      and rebuilds every scan vertex by eq 6 from the OpenMesh properties alone;
//   5. deforms the control in C++ (scaled by 1.25 about its centroid, then bent) and rebuilds
//      the scan over it with lm::Param::rebuild; checks the uniform scale against its analytic
//      bound and the round trip (re-parameterising the rebuilt scan over the deformed control
//      gives back every vertex's (r, alpha, beta, d));
//   6. measures the hand-over: a generated N-vertex OpenMesh grid (default 1,000,000) given to
//      lm::Mesh::create by pointer, against a memcpy of the same bytes (medians of 7 runs, or
//      --handover-runs; wall and thread CPU time). --handover-only runs this step alone (no
//      data directory needed).
//
// Writes DIR/control.obj, DIR/control_deformed.obj, DIR/scan_rebuilt_deformed.obj (default DIR
// target/cpp-examples/openmesh). Every check prints its figure and its bound; any failure
// exits 1. Exit 77 (a CTest skip) when the data directory is missing and CI is unset.
#include <layermesh.hpp>

#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/Mesh/TriMesh_ArrayKernelT.hh>
#include <OpenMesh/Tools/Utils/MeshCheckerT.hh>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <filesystem>
#include <iostream>
#include <memory>
#include <sstream>
#include <string>
#include <vector>

#ifndef LM_DATA_DIR
#define LM_DATA_DIR "../shared/data"
#endif

namespace {

using TriMesh = OpenMesh::TriMesh_ArrayKernelT<>;
using Point = TriMesh::Point;
static_assert(sizeof(Point) == 3 * sizeof(float), "OpenMesh's default Point is a packed Vec3f");

int failures = 0;
void check(bool ok, const std::string& what) {
  std::printf("  [%s] %s\n", ok ? "ok" : "FAIL", what.c_str());
  if (!ok) ++failures;
}
std::string fmt(const char* f, double a, double b = 0, double c = 0) {
  char buf[256];
  std::snprintf(buf, sizeof buf, f, a, b, c);
  return buf;
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}
// CPU time of the calling thread (user + system: the page faults of a fresh allocation count).
double thread_cpu_ms() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return 1e3 * double(ts.tv_sec) + 1e-6 * double(ts.tv_nsec);
}
double median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v[v.size() / 2];
}

// The triangles' vertex indices, face by face (OpenMesh keeps halfedges, not an index array).
std::vector<uint32_t> triangle_indices(const TriMesh& m) {
  std::vector<uint32_t> t;
  t.reserve(3 * m.n_faces());
  for (auto f : m.faces())
    for (auto v : f.vertices()) t.push_back(static_cast<uint32_t>(v.idx()));
  return t;
}

// The points handed to layermesh: OpenMesh's own contiguous Vec3f array.
lm::Mesh lm_mesh_of(const TriMesh& m, const std::vector<uint32_t>& tris) {
  return lm::Mesh::create(m.points()->data(), m.n_vertices(), sizeof(Point), tris);
}

struct Topology {
  long vertices, edges, faces, boundary_edges, boundary_loops, components, chi, genus;
  bool manifold_vertices;
};

// Counted on the TriMesh with OpenMesh's own queries.
Topology topology(const TriMesh& m) {
  Topology t{};
  t.vertices = static_cast<long>(m.n_vertices());
  t.edges = static_cast<long>(m.n_edges());
  t.faces = static_cast<long>(m.n_faces());
  t.manifold_vertices = true;
  for (auto v : m.vertices()) t.manifold_vertices = t.manifold_vertices && m.is_manifold(v);
  for (auto e : m.edges()) t.boundary_edges += m.is_boundary(e) ? 1 : 0;
  // Boundary loops: walk the boundary halfedges.
  std::vector<char> seen(m.n_halfedges(), 0);
  for (auto h : m.halfedges()) {
    if (!m.is_boundary(h) || seen[h.idx()]) continue;
    ++t.boundary_loops;
    for (auto g = h; !seen[g.idx()]; g = m.next_halfedge_handle(g)) seen[g.idx()] = 1;
  }
  // Components: flood fill over vertex-vertex circulators.
  std::vector<int> comp(m.n_vertices(), -1);
  std::vector<TriMesh::VertexHandle> stack;
  for (auto v : m.vertices()) {
    if (comp[v.idx()] >= 0) continue;
    const int c = static_cast<int>(t.components++);
    comp[v.idx()] = c;
    stack.assign(1, v);
    while (!stack.empty()) {
      auto u = stack.back();
      stack.pop_back();
      for (auto w : m.vv_range(u))
        if (comp[w.idx()] < 0) {
          comp[w.idx()] = c;
          stack.push_back(w);
        }
    }
  }
  t.chi = t.vertices - t.edges + t.faces;
  t.genus = (2 * t.components - t.chi - t.boundary_loops) / 2;
  return t;
}

std::string data_dir() {
  if (const char* d = std::getenv("LAYERMESH_DATA")) return d;
  return LM_DATA_DIR;
}

// Rotation of (y, z) about the centroid by an angle growing along y: a bend.
Point bend(const Point& p, const Point& c, float ymin, float yext, float angle) {
  const float t = (p[1] - ymin) / yext;
  const float a = angle * t * t;
  const float y = p[1] - c[1], z = p[2] - c[2];
  return Point(p[0], c[1] + std::cos(a) * y - std::sin(a) * z, c[2] + std::sin(a) * y + std::cos(a) * z);
}

int handover(std::size_t target_vertices, int runs) {
  std::printf("\n== hand-over of a %zu-vertex OpenMesh grid to lm::Mesh::create\n", target_vertices);
  const std::size_t side = static_cast<std::size_t>(std::ceil(std::sqrt(double(target_vertices))));
  TriMesh grid;
  grid.reserve(side * side, 3 * side * side, 2 * side * side);
  std::vector<TriMesh::VertexHandle> vh(side * side);
  for (std::size_t j = 0; j < side; ++j)
    for (std::size_t i = 0; i < side; ++i)
      vh[j * side + i] = grid.add_vertex(Point(float(i) / float(side), float(j) / float(side),
                                               0.01f * std::sin(0.05f * float(i)) * std::cos(0.07f * float(j))));
  for (std::size_t j = 0; j + 1 < side; ++j)
    for (std::size_t i = 0; i + 1 < side; ++i) {
      const auto a = vh[j * side + i], b = vh[j * side + i + 1], c = vh[(j + 1) * side + i], d = vh[(j + 1) * side + i + 1];
      grid.add_face(a, b, d);
      grid.add_face(a, d, c);
    }
  const std::size_t nv = grid.n_vertices(), nf = grid.n_faces();
  auto t0 = std::chrono::steady_clock::now();
  const std::vector<uint32_t> tris = triangle_indices(grid);
  const double gather_ms = ms_since(t0);
  const std::size_t pos_bytes = nv * sizeof(Point), tri_bytes = tris.size() * sizeof(uint32_t);
  std::vector<double> create_ms, c_create_ms, memcpy_ms, memcpy_new_ms;
  std::vector<double> create_cpu, c_create_cpu, memcpy_cpu, memcpy_new_cpu;
  std::vector<char> sink(pos_bytes + tri_bytes, 1);
  std::size_t vertices_seen = 0;
  auto wrapper = [&] {
    const double c = thread_cpu_ms();
    const auto t = std::chrono::steady_clock::now();
    {
      lm::Mesh m = lm_mesh_of(grid, tris);
      vertices_seen = m.vertex_count();
    }
    create_ms.push_back(ms_since(t));
    create_cpu.push_back(thread_cpu_ms() - c);
  };
  auto c_call = [&] {
    const double c = thread_cpu_ms();
    const auto t = std::chrono::steady_clock::now();
    LmMesh* raw = nullptr;
    if (lm_mesh_create(grid.points()->data(), nv, sizeof(Point), tris.data(), nf, &raw) == LM_STATUS_OK)
      lm_mesh_destroy(raw);
    c_create_ms.push_back(ms_since(t));
    c_create_cpu.push_back(thread_cpu_ms() - c);
  };
  for (int run = 0; run < runs; ++run) {
    if (run % 2) {
      wrapper();
      c_call();
    } else {
      c_call();
      wrapper();
    }
    // One copy of the same bytes into a warm buffer, and into a new allocation (its page
    // faults included, as the library's copy pays them).
    double c = thread_cpu_ms();
    auto t = std::chrono::steady_clock::now();
    std::memcpy(sink.data(), grid.points(), pos_bytes);
    std::memcpy(sink.data() + pos_bytes, tris.data(), tri_bytes);
    memcpy_ms.push_back(ms_since(t));
    memcpy_cpu.push_back(thread_cpu_ms() - c);
    c = thread_cpu_ms();
    t = std::chrono::steady_clock::now();
    {
      std::unique_ptr<char[]> fresh(new char[pos_bytes + tri_bytes]);
      std::memcpy(fresh.get(), grid.points(), pos_bytes);
      std::memcpy(fresh.get() + pos_bytes, tris.data(), tri_bytes);
      volatile char keep = fresh[(pos_bytes + tri_bytes) / 2];
      (void)keep;
    }
    memcpy_new_ms.push_back(ms_since(t));
    memcpy_new_cpu.push_back(thread_cpu_ms() - c);
  }
  check(vertices_seen == nv, fmt("lm::Mesh has the grid's %.0f vertices (%.0f triangles)", double(nv), double(nf)));
  std::printf("  vertices %zu, triangles %zu, positions %.1f MB + indices %.1f MB\n", nv, nf, pos_bytes / 1e6,
              tri_bytes / 1e6);
  std::printf("  gather triangle indices from OpenMesh: %.1f ms (not a copy: OpenMesh has no index array)\n", gather_ms);
  std::printf("  lm::Mesh::create (pointer + stride %zu, create + destroy): median %.1f ms (CPU %.1f ms)\n",
              sizeof(Point), median(create_ms), median(create_cpu));
  std::printf("  lm_mesh_create, C call (create + destroy):             median %.1f ms (CPU %.1f ms)\n",
              median(c_create_ms), median(c_create_cpu));
  std::printf("  memcpy of the same %.1f MB, warm buffer:                median %.1f ms (CPU %.1f ms)\n",
              (pos_bytes + tri_bytes) / 1e6, median(memcpy_ms), median(memcpy_cpu));
  std::printf("  new[] + memcpy of the same bytes (page faults included): median %.1f ms (CPU %.1f ms)\n",
              median(memcpy_new_ms), median(memcpy_new_cpu));
  std::printf("  ratio create / memcpy: %.2f (warm), %.2f (new allocation); CPU %.2f (warm), %.2f (new); wrapper / C: "
              "%.3f (medians of %d)\n",
              median(create_ms) / median(memcpy_ms), median(create_ms) / median(memcpy_new_ms),
              median(create_cpu) / median(memcpy_cpu), median(create_cpu) / median(memcpy_new_cpu),
              median(create_ms) / median(c_create_ms), runs);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  std::string scan_path, out_dir = "target/cpp-examples/openmesh";
  unsigned faces = 1000;
  std::size_t handover_vertices = 1000000;
  int handover_runs = 7;
  bool handover_only = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> std::string {
      if (i + 1 >= argc) {
        std::cerr << "openmesh_layered: " << a << " needs a value\n";
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--faces") faces = static_cast<unsigned>(std::stoul(next()));
    else if (a == "--out") out_dir = next();
    else if (a == "--handover-vertices") handover_vertices = std::stoul(next());
    else if (a == "--handover-runs") handover_runs = std::max(1, std::stoi(next()));
    else if (a == "--handover-only") handover_only = true;
    else if (!a.empty() && a[0] == '-') {
      std::cerr << "usage: openmesh_layered [SCAN] [--faces N] [--out DIR] [--handover-vertices N] "
                   "[--handover-runs N] [--handover-only]\n";
      return 2;
    } else scan_path = a;
  }
  if (handover_only) {
    std::printf("%s, OpenMesh %d.%d\n", lm::version(), int(OM_GET_VER), int(OM_GET_MAJ));
    try {
      if (handover(std::max<std::size_t>(handover_vertices, 4), handover_runs) != 0) ++failures;
    } catch (const lm::Error& e) {
      std::fprintf(stderr, "openmesh_layered: %s (%s)\n", e.what(), e.status_name());
      return 1;
    }
    return failures ? 1 : 0;
  }
  if (scan_path.empty()) {
    scan_path = data_dir() + "/horse.ply";
    if (!std::filesystem::exists(scan_path)) {
      const bool ci = std::getenv("CI") != nullptr;
      std::fprintf(stderr, "openmesh_layered: %s is missing (set LAYERMESH_DATA)%s\n", scan_path.c_str(),
                   ci ? "; CI is set: failing" : "; skipping");
      return ci ? 1 : 77;
    }
  }
  std::filesystem::create_directories(out_dir);
  std::printf("%s, OpenMesh %d.%d\n", lm::version(), int(OM_GET_VER), int(OM_GET_MAJ));

  try {
    // 1. Read with OpenMesh; hand the points over by pointer and stride.
    std::printf("\n== 1. %s read with OpenMesh::IO::read_mesh\n", scan_path.c_str());
    TriMesh scan;
    if (!OpenMesh::IO::read_mesh(scan, scan_path)) {
      std::fprintf(stderr, "openmesh_layered: OpenMesh cannot read %s\n", scan_path.c_str());
      return 1;
    }
    const std::vector<uint32_t> scan_tris = triangle_indices(scan);
    const lm::Mesh lm_scan = lm_mesh_of(scan, scan_tris);
    std::printf("  %zu vertices, %zu faces\n", scan.n_vertices(), scan.n_faces());
    {
      std::vector<float> back(3 * lm_scan.vertex_count());
      lm_scan.copy_positions(back);
      check(lm_scan.vertex_count() == scan.n_vertices() && lm_scan.triangle_count() == scan.n_faces() &&
                std::memcmp(back.data(), scan.points(), back.size() * sizeof(float)) == 0,
            "lm::Mesh holds OpenMesh's points bit for bit (handed over as points(), stride 12)");
    }
    const LmTopologyReport scan_topo = lm_scan.topology();
    const double diag = scan_topo.diagonal;

    // 2. The injective control mesh and the parameterisation.
    std::printf("\n== 2. lm::simplify_injective to %u faces\n", faces);
    lm::SimplifyOptions so;
    so.target_triangles = faces;
    int last_percent = -1;
    auto t0 = std::chrono::steady_clock::now();
    const lm::Simplified s = lm::simplify_injective(lm_scan, so, [&](float f) {
      const int p = static_cast<int>(f * 10) * 10;
      if (p != last_percent) {
        last_percent = p;
        std::printf("  %d%%", p);
        std::fflush(stdout);
      }
    });
    std::printf("\n  %.1f s: %llu triangles, %llu violations, mapped %.4f, fold test exactly once %.4f, Metro "
                "hausdorff %.3g of the diagonal\n",
                ms_since(t0) / 1000, (unsigned long long)s.report.triangles, (unsigned long long)s.report.violations,
                s.report.mapped_fraction, s.report.fold_exactly_once_fraction,
                s.report.metro_hausdorff / s.report.metro_diagonal);
    // The scan's own folds (triangles failing the test over the scan itself) cannot be mapped
    // one-to-one by any control: they are left out of the constraint and counted.
    check(s.report.violations <= s.report.initial_violations,
          fmt("injective except the scan's own folds: %.0f violations <= %.0f initial violations",
              double(s.report.violations), double(s.report.initial_violations)));
    check(s.report.triangles <= faces, fmt("control has %.0f <= %.0f triangles", double(s.report.triangles), faces));

    // 3. The control as an OpenMesh TriMesh; the parameterisation as OpenMesh properties.
    std::printf("\n== 3. control -> OpenMesh TriMesh, (face, alpha, beta, d) -> scan vertex properties\n");
    const std::size_t cv = s.control.vertex_count(), ct = s.control.triangle_count();
    TriMesh control;
    control.reserve(cv, 3 * ct / 2 + 3, ct);
    std::vector<TriMesh::VertexHandle> cvh(cv);
    for (std::size_t i = 0; i < cv; ++i) cvh[i] = control.add_vertex(Point(0, 0, 0));
    // layermesh writes the positions straight into OpenMesh's point array.
    s.control.copy_positions(lm::Span<float>(control.point(cvh[0]).data(), 3 * cv));
    std::vector<uint32_t> ctris(3 * ct);
    s.control.copy_triangles(ctris);
    std::size_t rejected_faces = 0;
    for (std::size_t f = 0; f < ct; ++f) {
      const auto fh = control.add_face(cvh[ctris[3 * f]], cvh[ctris[3 * f + 1]], cvh[ctris[3 * f + 2]]);
      if (!fh.is_valid() || static_cast<std::size_t>(fh.idx()) != f) ++rejected_faces;
    }
    check(rejected_faces == 0, fmt("OpenMesh's add_face accepted all %.0f control triangles, in order (rejected %.0f)",
                                   double(ct), double(rejected_faces)));

    OpenMesh::VPropHandleT<OpenMesh::FaceHandle> p_face;
    OpenMesh::VPropHandleT<float> p_alpha, p_beta, p_d;
    scan.add_property(p_face, "lm:face");
    scan.add_property(p_alpha, "lm:alpha");
    scan.add_property(p_beta, "lm:beta");
    scan.add_property(p_d, "lm:d");
    const std::size_t n = s.param.point_count();
    std::vector<uint32_t> face_index(n);
    std::vector<uint8_t> status(n);
    // alpha, beta, d land in the properties' own arrays; the face index needs a handle type.
    s.param.copy({face_index, scan.property(p_alpha).data_vector(), scan.property(p_beta).data_vector(),
                  scan.property(p_d).data_vector(), status});
    for (auto v : scan.vertices()) scan.property(p_face, v) = control.face_handle(static_cast<int>(face_index[v.idx()]));
    const std::size_t mapped = static_cast<std::size_t>(std::count(status.begin(), status.end(), LM_PARAM_STATUS_MAPPED));
    std::printf("  %zu scan vertices, %zu mapped\n", n, mapped);

    // Eq 6 from the OpenMesh data alone: x = a (v_r + d n_r) + b (v_s + d n_s) + (1-a-b) (v_t + d n_t),
    // corners in layermesh's order (r, s, t) = the face's vertices starting at its first
    // halfedge's target... taken from the control's triangle list, with layermesh's normals.
    std::vector<float> cnormals(3 * cv);
    s.control.copy_vertex_normals(cnormals);
    double eq6_err = 0;
    for (auto v : scan.vertices()) {
      if (status[v.idx()] != LM_PARAM_STATUS_MAPPED) continue;
      const int f = scan.property(p_face, v).idx();
      const double a = scan.property(p_alpha, v), b = scan.property(p_beta, v), d = scan.property(p_d, v);
      const double w[3] = {a, b, 1 - a - b};
      double x[3] = {0, 0, 0};
      for (int k = 0; k < 3; ++k) {
        const uint32_t c = ctris[3 * f + k];
        const Point& p = control.point(cvh[c]);
        for (int j = 0; j < 3; ++j) x[j] += w[k] * (p[j] + d * cnormals[3 * c + j]);
      }
      const Point& q = scan.point(v);
      eq6_err = std::max(eq6_err, std::sqrt((x[0] - q[0]) * (x[0] - q[0]) + (x[1] - q[1]) * (x[1] - q[1]) +
                                            (x[2] - q[2]) * (x[2] - q[2])));
    }
    check(eq6_err <= 1e-5 * diag,
          fmt("eq 6 from the OpenMesh properties rebuilds every mapped scan vertex: max error %.3g = %.3g of the "
              "diagonal (bound 1e-5, float properties)",
              eq6_err, eq6_err / diag));

    // 4. Manifold and genus, by OpenMesh.
    std::printf("\n== 4. OpenMesh's checks of the control\n");
    OpenMesh::Utils::MeshCheckerT<TriMesh> checker(control);
    std::ostringstream checker_log;
    check(checker.check(OpenMesh::Utils::MeshCheckerT<TriMesh>::CHECK_ALL, checker_log),
          "OpenMesh::Utils::MeshCheckerT::check() passes" + checker_log.str());
    const Topology tc = topology(control), ts = topology(scan);
    std::printf("  scan:    V %ld E %ld F %ld, chi %ld, boundary loops %ld, components %ld, genus %ld\n", ts.vertices,
                ts.edges, ts.faces, ts.chi, ts.boundary_loops, ts.components, ts.genus);
    std::printf("  control: V %ld E %ld F %ld, chi %ld, boundary loops %ld, components %ld, genus %ld\n", tc.vertices,
                tc.edges, tc.faces, tc.chi, tc.boundary_loops, tc.components, tc.genus);
    check(tc.manifold_vertices, "every control vertex is manifold (TriMesh::is_manifold)");
    check(tc.boundary_edges == ts.boundary_edges && tc.boundary_loops == ts.boundary_loops,
          fmt("the control has the scan's boundary: %.0f edges in %.0f loops", double(tc.boundary_edges),
              double(tc.boundary_loops)));
    check(tc.genus == ts.genus && tc.components == ts.components,
          fmt("the control keeps the scan's genus %.0f and %.0f component(s)", double(tc.genus), double(tc.components)));
    check(tc.genus == scan_topo.genus, "OpenMesh's genus equals lm_mesh_topology's");
    OpenMesh::IO::write_mesh(control, out_dir + "/control.obj");

    // 5. Deform the control in C++, rebuild the scan over it.
    std::printf("\n== 5. rebuild the scan over a deformed control\n");
    Point centroid(0, 0, 0);
    float ymin = 1e30f, ymax = -1e30f;
    for (auto v : control.vertices()) {
      centroid += control.point(v);
      ymin = std::min(ymin, control.point(v)[1]);
      ymax = std::max(ymax, control.point(v)[1]);
    }
    centroid /= static_cast<float>(cv);
    const float scale = 1.25f;
    std::vector<float> rebuilt(3 * n), rebuilt_scaled(3 * n);
    // (a) the control itself: the scan comes back to float rounding.
    s.param.rebuild(s.control, rebuilt);
    double self_err = 0;
    for (std::size_t i = 0; i < n; ++i)
      if (status[i] == LM_PARAM_STATUS_MAPPED)
        for (int j = 0; j < 3; ++j)
          self_err = std::max(self_err, double(std::fabs(rebuilt[3 * i + j] - scan.point(scan.vertex_handle(int(i)))[j])));
    check(self_err <= 1e-6 * diag, fmt("rebuild over the control itself: max coordinate error %.3g = %.3g of the "
                                       "diagonal (bound 1e-6)",
                                       self_err, self_err / diag));
    // (b) uniformly scaled: x' = c + s (p - c) + d n, so |x' - (c + s (x - c))| <= |s - 1| |d|.
    TriMesh deformed = control;
    for (auto v : deformed.vertices()) deformed.set_point(v, centroid + (control.point(v) - centroid) * scale);
    const lm::Mesh lm_scaled = lm_mesh_of(deformed, ctris);
    s.param.rebuild(lm_scaled, rebuilt_scaled);
    double worst_excess = 0, worst_offset = 0;
    for (auto v : scan.vertices()) {
      if (status[v.idx()] != LM_PARAM_STATUS_MAPPED) continue;
      const Point want = centroid + (scan.point(v) - centroid) * scale;
      double e2 = 0;
      for (int j = 0; j < 3; ++j) e2 += std::pow(rebuilt_scaled[3 * v.idx() + j] - want[j], 2);
      const double bound = std::fabs(scale - 1.0) * std::fabs(scan.property(p_d, v));
      worst_excess = std::max(worst_excess, std::sqrt(e2) - bound);
      worst_offset = std::max(worst_offset, std::sqrt(e2));
    }
    check(worst_excess <= 2e-6 * diag,
          fmt("scaled %.2f: every rebuilt vertex within |s-1| |d| of the scaled scan (largest offset %.3g, largest "
              "excess over the bound %.3g, allowed 2e-6 of the diagonal)",
              scale, worst_offset, worst_excess));
    // Round trip: re-parameterise the rebuilt scan over the deformed control (same envelope);
    // a vertex comes back when it finds its own control face and (alpha, beta, d) again.
    std::vector<double> a64(n), b64(n), d64(n);
    s.param.copy_f64({{}, a64, b64, d64, {}});
    lm::ParamOptions po;
    po.max_abs_d = s.param.report().max_abs_d_limit;
    auto round_trip = [&](const lm::Mesh& deformed_control, const std::vector<float>& points, const char* label,
                          double bound) {
      const lm::Param again = lm::Param::build_points(deformed_control, points.data(), n, 0, po);
      std::vector<uint32_t> face2(n);
      std::vector<double> a2(n), b2(n), d2(n);
      again.copy_f64({face2, a2, b2, d2, {}});
      std::size_t back = 0, other_face = 0, considered = 0;
      double worst_ab = 0, worst_d = 0;
      for (std::size_t i = 0; i < n; ++i) {
        if (status[i] != LM_PARAM_STATUS_MAPPED) continue;
        ++considered;
        if (face2[i] != face_index[i]) {
          ++other_face;
          continue;
        }
        const double ab = std::max(std::fabs(a2[i] - a64[i]), std::fabs(b2[i] - b64[i]));
        const double dd = std::fabs(d2[i] - d64[i]);
        if (ab <= 1e-4 && dd <= 1e-5 * diag) {
          ++back;
          worst_ab = std::max(worst_ab, ab);
          worst_d = std::max(worst_d, dd);
        }
      }
      const double fraction = double(back) / double(considered);
      std::printf("  %s: %zu of %zu mapped vertices come back to their own (r, alpha, beta, d) (|d alpha|, |d beta| "
                  "<= %.3g, |d d| <= %.3g of the diagonal); %zu find another face, %zu the same face at another "
                  "(alpha, beta, d)\n",
                  label, back, considered, worst_ab, worst_d / diag, other_face, considered - back - other_face);
      check(fraction >= bound, std::string("round trip over the ") + label +
                                   fmt(" control: %.5f of the vertices come back (bound %.4f; alpha, beta within "
                                       "1e-4, d within 1e-5 of the diagonal)",
                                       fraction, bound));
    };
    round_trip(lm_scaled, rebuilt_scaled, "scaled", 0.9999);
    // (c) scaled and bent: a bend can fold some normal-volumes over each other, where a rebuilt
    // point then has a nearer solution: most, not all, vertices must come back.
    const float bend_angle = 0.6f;
    for (auto v : deformed.vertices())
      deformed.set_point(v, bend(deformed.point(v), centroid, centroid[1] + (ymin - centroid[1]) * scale,
                                 (ymax - ymin) * scale, bend_angle));
    const lm::Mesh lm_bent = lm_mesh_of(deformed, ctris);
    s.param.rebuild(lm_bent, rebuilt);
    round_trip(lm_bent, rebuilt, "scaled and bent (0.6 rad)", 0.995);
    OpenMesh::IO::write_mesh(deformed, out_dir + "/control_deformed.obj");
    TriMesh scan_deformed = scan;
    for (auto v : scan_deformed.vertices())
      scan_deformed.set_point(v, Point(rebuilt[3 * v.idx()], rebuilt[3 * v.idx() + 1], rebuilt[3 * v.idx() + 2]));
    OpenMesh::IO::write_mesh(scan_deformed, out_dir + "/scan_rebuilt_deformed.obj");
    std::printf("  wrote %s/{control,control_deformed,scan_rebuilt_deformed}.obj\n", out_dir.c_str());

    // 6. The hand-over cost.
    if (handover_vertices > 0 && handover(handover_vertices, handover_runs) != 0) ++failures;
  } catch (const lm::Error& e) {
    std::fprintf(stderr, "openmesh_layered: %s (%s)\n", e.what(), e.status_name());
    return 1;
  }
  if (failures) {
    std::printf("\nopenmesh_layered: %d check(s) FAILED\n", failures);
    return 1;
  }
  std::printf("\nopenmesh_layered: all checks passed\n");
  return 0;
}
