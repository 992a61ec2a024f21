// cgal_metro: layermesh's Metro distance (lm::metro, include/layermesh.hpp) cross-validated
// against CGAL's certified bounded-error Hausdorff distance, on CGAL::Surface_mesh meshes;
// then a CGAL round trip of a layermesh control mesh (docs/cpp.md walks through the output).
//
//   cgal_metro [--samples N] [--faces N]
//
// Three pairs (A, B), each measured both ways (A -> B: samples on A, distance to B):
//   horse      horse.ply against a CGAL-simplified control (Surface_mesh_simplification::
//              edge_collapse, Lindstrom-Turk, stopped at --faces edges' worth, default 2000 faces);
//   nefertiti  nefertiti-lowres.obj against layermesh's own injective control
//              (lm::simplify_injective to --faces);
//   sphere     an analytic pair: a 4,608-triangle sphere of radius 1 against the same mesh
//              scaled by 1.01.
// Both meshes of a pair are CGAL::Surface_mesh<Epick::Point_3> whose coordinates are rounded to
// float (the C ABI's precision), so that CGAL and layermesh measure the same geometry.
//
// Per direction:
//   CGAL  bounded_error_Hausdorff_distance(A, B, e) with e = 1e-4 of A's bounding-box diagonal:
//         an estimate h within e of the true one-sided Hausdorff distance H, so H is in
//         [h - e, h + e] (certified);
//         approximate_Hausdorff_distance(A, B) with N random face samples, and the mean and RMS
//         of those samples' distances (sample_triangle_mesh + an AABB tree; the same samples);
//   lm    lm::metro with its default sampling (every vertex, N edge and N face samples): max;
//         lm::metro with N face samples only (as CGAL's): mean and RMS.
// Asserted (exit 1 otherwise):
//   - layermesh's max <= h + e (a sampled maximum never exceeds the true one; 1e-6 e of float
//     slack), and >= h - e - slack, where slack = sqrt(2 S / N) (S = A's area): every point of
//     A lies within about one sample cell's diagonal of a sample, the distance to B is
//     1-Lipschitz, so a sampled maximum falls short of H by at most about that. The example
//     prints the measured shortfall max(0, h - e - max) beside the slack; when it is not 0, it
//     measures again with 8 N samples, and that maximum must lie inside [h - e, h + e];
//   - the mean and RMS within 1 % of CGAL's at the same sample count.
// Then the CGAL round trip: the nefertiti control, built by layermesh, goes into a
// Surface_mesh and must pass CGAL's does_self_intersect (false), is_closed and
// is_outward_oriented.
// Exit 77 (a CTest skip) when the data directory is missing and CI is unset.
#include <layermesh.hpp>

#include "shapes.hpp"

#include <CGAL/AABB_face_graph_triangle_primitive.h>
#include <CGAL/AABB_traits.h>
#include <CGAL/AABB_tree.h>
#include <CGAL/Exact_predicates_inexact_constructions_kernel.h>
#include <CGAL/Polygon_mesh_processing/IO/polygon_mesh_io.h>
#include <CGAL/Polygon_mesh_processing/distance.h>
#include <CGAL/Polygon_mesh_processing/measure.h>
#include <CGAL/Polygon_mesh_processing/orientation.h>
#include <CGAL/Polygon_mesh_processing/self_intersections.h>
#include <CGAL/Surface_mesh.h>
#include <CGAL/Surface_mesh_simplification/Policies/Edge_collapse/Count_stop_predicate.h>
#include <CGAL/Surface_mesh_simplification/edge_collapse.h>
#include <CGAL/boost/graph/helpers.h>
#include <CGAL/version.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iterator>
#include <string>
#include <vector>

#ifndef LM_DATA_DIR
#define LM_DATA_DIR "../shared/data"
#endif

namespace {

using K = CGAL::Exact_predicates_inexact_constructions_kernel;
using Point = K::Point_3;
using SurfaceMesh = CGAL::Surface_mesh<Point>;
namespace PMP = CGAL::Polygon_mesh_processing;
namespace SMS = CGAL::Surface_mesh_simplification;
using Primitive = CGAL::AABB_face_graph_triangle_primitive<SurfaceMesh>;
using Tree = CGAL::AABB_tree<CGAL::AABB_traits<K, Primitive>>;

int failures = 0;
void check(bool ok, const char* what) {
  std::printf("  [%s] %s\n", ok ? "ok" : "FAIL", what);
  if (!ok) ++failures;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

std::string data_dir() {
  if (const char* d = std::getenv("LAYERMESH_DATA")) return d;
  return LM_DATA_DIR;
}

// Rounds every coordinate to float: the geometry layermesh sees.
void round_to_float(SurfaceMesh& m) {
  for (auto v : m.vertices()) {
    const Point& p = m.point(v);
    m.point(v) = Point(static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()));
  }
}

// A Surface_mesh as an lm::Mesh: the points converted to float (the ABI's type; Epick stores
// doubles, so this is a conversion, not a hand-over) and the triangles' vertex indices.
lm::Mesh lm_mesh_of(const SurfaceMesh& m) {
  std::vector<float> xyz;
  xyz.reserve(3 * m.number_of_vertices());
  for (auto v : m.vertices()) {
    const Point& p = m.point(v);
    xyz.insert(xyz.end(), {float(p.x()), float(p.y()), float(p.z())});
  }
  std::vector<uint32_t> tris;
  tris.reserve(3 * m.number_of_faces());
  for (auto f : m.faces())
    for (auto v : CGAL::vertices_around_face(m.halfedge(f), m)) tris.push_back(static_cast<uint32_t>(v.idx()));
  return lm::Mesh::create(xyz, tris);
}

// An lm::Mesh as a Surface_mesh (add_face refuses non-manifold configurations: counted).
SurfaceMesh surface_mesh_of(const lm::Mesh& m, std::size_t* rejected) {
  std::vector<float> xyz(3 * m.vertex_count());
  std::vector<uint32_t> tris(3 * m.triangle_count());
  m.copy_positions(xyz);
  m.copy_triangles(tris);
  SurfaceMesh s;
  std::vector<SurfaceMesh::Vertex_index> vh(m.vertex_count());
  for (std::size_t i = 0; i < vh.size(); ++i) vh[i] = s.add_vertex(Point(xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2]));
  *rejected = 0;
  for (std::size_t f = 0; f < m.triangle_count(); ++f)
    if (s.add_face(vh[tris[3 * f]], vh[tris[3 * f + 1]], vh[tris[3 * f + 2]]) == SurfaceMesh::null_face()) ++*rejected;
  return s;
}

SurfaceMesh surface_mesh_of(const shapes::Soup& soup) {
  SurfaceMesh s;
  std::vector<SurfaceMesh::Vertex_index> vh(soup.vertex_count());
  for (std::size_t i = 0; i < vh.size(); ++i)
    vh[i] = s.add_vertex(Point(soup.xyz[3 * i], soup.xyz[3 * i + 1], soup.xyz[3 * i + 2]));
  for (std::size_t f = 0; f < soup.triangle_count(); ++f)
    s.add_face(vh[soup.indices[3 * f]], vh[soup.indices[3 * f + 1]], vh[soup.indices[3 * f + 2]]);
  return s;
}

double diagonal(const SurfaceMesh& m) {
  const CGAL::Bbox_3 b = PMP::bbox(m);
  return std::sqrt(std::pow(b.xmax() - b.xmin(), 2) + std::pow(b.ymax() - b.ymin(), 2) + std::pow(b.zmax() - b.zmin(), 2));
}

struct SampleStats {
  double max = 0, mean = 0, rms = 0;
  std::size_t samples = 0;
};

// CGAL's approximate figures: N random face samples on `a` (sample_triangle_mesh, seeded), each
// sample's distance to `b` through an AABB tree.
SampleStats cgal_sampled(const SurfaceMesh& a, const SurfaceMesh& b, std::size_t n) {
  std::vector<Point> samples;
  PMP::sample_triangle_mesh(a, std::back_inserter(samples),
                            CGAL::parameters::number_of_points_on_faces(n)
                                .do_sample_vertices(false)
                                .do_sample_edges(false)
                                .random_seed(20261221));
  Tree tree(faces(b).first, faces(b).second, b);
  tree.accelerate_distance_queries();
  SampleStats s;
  double sum = 0, sum2 = 0;
  for (const Point& p : samples) {
    const double d2 = CGAL::to_double(tree.squared_distance(p));
    const double d = std::sqrt(d2);
    s.max = std::max(s.max, d);
    sum += d;
    sum2 += d2;
  }
  s.samples = samples.size();
  s.mean = sum / double(s.samples);
  s.rms = std::sqrt(sum2 / double(s.samples));
  return s;
}

struct Direction {
  const char* name;
  double lm_max, lm_mean, lm_rms;
  uint64_t lm_samples;
};

void compare_direction(const char* label, const SurfaceMesh& a, const SurfaceMesh& b, double h, double t_bounded,
                       double lm_max, double lm_max_dense, std::size_t dense_n, double lm_mean, double lm_rms,
                       uint64_t lm_face_samples, double e, std::size_t n) {
  auto t0 = std::chrono::steady_clock::now();
  const double approx = PMP::approximate_Hausdorff_distance<CGAL::Sequential_tag>(
      a, b, CGAL::parameters::number_of_points_on_faces(n).random_seed(7));
  const double t_approx = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  const SampleStats cg = cgal_sampled(a, b, n);
  const double t_sampled = seconds_since(t0);
  const double area = CGAL::to_double(PMP::area(a));
  const double slack = std::sqrt(2.0 * area / double(n));
  const double lo = h - e, hi = h + e;
  const double shortfall = std::max(0.0, lo - lm_max);
  std::printf("  %s\n", label);
  std::printf("    CGAL bounded_error_Hausdorff_distance: %.6g, certified interval [%.6g, %.6g] (e = %.3g; %.1f s)\n", h,
              lo, hi, e, t_bounded);
  std::printf("    CGAL approximate_Hausdorff_distance (%zu face samples + vertices + edges): %.6g (%.1f s)\n", n,
              approx, t_approx);
  std::printf("    layermesh max (vertices + %zu edge + %zu face samples): %.6g; h - max = %.3g; shortfall below "
              "the interval %.3g, slack sqrt(2 S/N) = %.3g\n",
              n, n, lm_max, h - lm_max, shortfall, slack);
  std::printf("    mean: layermesh %.6g, CGAL %.6g (ratio %.5f); RMS: layermesh %.6g, CGAL %.6g (ratio %.5f); %llu vs "
              "%zu face samples (CGAL %.1f s)\n",
              lm_mean, cg.mean, lm_mean / cg.mean, lm_rms, cg.rms, lm_rms / cg.rms,
              (unsigned long long)lm_face_samples, cg.samples, t_sampled);
  char buf[320];
  std::snprintf(buf, sizeof buf, "max %.6g <= h + e = %.6g", lm_max, hi);
  check(lm_max <= hi + 1e-6 * e, buf);
  std::snprintf(buf, sizeof buf, "max %.6g >= h - e - slack = %.6g", lm_max, lo - slack);
  check(lm_max >= lo - slack, buf);
  if (dense_n > 0) {
    // The sampled maximum fell below the certified interval: the same measure with 8 times the
    // samples shows the shortfall shrinking with the sample spacing, into the interval.
    const double dense_slack = std::sqrt(2.0 * area / double(dense_n));
    std::printf("    layermesh max with %zu edge + %zu face samples: %.6g; h - max = %.3g; shortfall below the interval "
                "%.3g (slack %.3g)\n",
                dense_n, dense_n, lm_max_dense, h - lm_max_dense, std::max(0.0, lo - lm_max_dense), dense_slack);
    std::snprintf(buf, sizeof buf, "with %zu samples the max %.6g is inside the certified interval [%.6g, %.6g]",
                  dense_n, lm_max_dense, lo, hi);
    check(lm_max_dense >= lo && lm_max_dense <= hi + 1e-6 * e && lm_max_dense >= lm_max, buf);
  }
  std::snprintf(buf, sizeof buf, "CGAL's sampled max %.6g and approximate_Hausdorff_distance %.6g <= h + e", cg.max,
                approx);
  check(cg.max <= hi + 1e-6 * e && approx <= hi + 1e-6 * e, buf);
  std::snprintf(buf, sizeof buf, "mean within 1 %% of CGAL's (%.3f %%)", 100 * (lm_mean / cg.mean - 1));
  check(std::fabs(lm_mean / cg.mean - 1) <= 0.01, buf);
  std::snprintf(buf, sizeof buf, "RMS within 1 %% of CGAL's (%.3f %%)", 100 * (lm_rms / cg.rms - 1));
  check(std::fabs(lm_rms / cg.rms - 1) <= 0.01, buf);
}

// One pair: layermesh both ways (max with the default sampling, mean/RMS with face samples
// only), CGAL both ways.
void compare_pair(const char* name, const SurfaceMesh& a, const SurfaceMesh& b, std::size_t n) {
  const lm::Mesh la = lm_mesh_of(a), lb = lm_mesh_of(b);
  const double diag = diagonal(a);
  const double e = 1e-4 * diag;
  std::printf("\n== %s: A %zu triangles, B %zu triangles, diagonal of A %.6g\n", name, std::size_t(a.number_of_faces()),
              std::size_t(b.number_of_faces()), diag);
  lm::MetroOptions full;
  full.face_samples = n;
  auto t0 = std::chrono::steady_clock::now();
  const LmMetroReport r = lm::metro(la, lb, full);
  const double t_full = seconds_since(t0);
  lm::MetroOptions faces_only;
  faces_only.flags = LM_METRO_SAMPLE_FACES;
  faces_only.face_samples = n;
  t0 = std::chrono::steady_clock::now();
  const LmMetroReport f = lm::metro(la, lb, faces_only);
  std::printf("  lm::metro: %.1f s (vertices + edges + faces), %.1f s (faces only)\n", t_full, seconds_since(t0));
  t0 = std::chrono::steady_clock::now();
  const double h_ab = PMP::bounded_error_Hausdorff_distance<CGAL::Sequential_tag>(a, b, e);
  const double t_ab = seconds_since(t0);
  t0 = std::chrono::steady_clock::now();
  const double h_ba = PMP::bounded_error_Hausdorff_distance<CGAL::Sequential_tag>(b, a, e);
  const double t_ba = seconds_since(t0);
  std::size_t dense_n = 0;
  LmMetroReport dense{};
  if (r.forward.max < h_ab - e || r.backward.max < h_ba - e) {
    lm::MetroOptions more;
    dense_n = 8 * n;
    more.face_samples = dense_n;
    t0 = std::chrono::steady_clock::now();
    dense = lm::metro(la, lb, more);
    std::printf("  lm::metro with %zu samples: %.1f s (a maximum fell below CGAL's interval)\n", dense_n,
                seconds_since(t0));
  }
  const bool dense_ab = dense_n > 0 && r.forward.max < h_ab - e, dense_ba = dense_n > 0 && r.backward.max < h_ba - e;
  compare_direction("A -> B", a, b, h_ab, t_ab, r.forward.max, dense.forward.max, dense_ab ? dense_n : 0,
                    f.forward.mean, f.forward.rms, f.forward.samples, e, n);
  compare_direction("B -> A", b, a, h_ba, t_ba, r.backward.max, dense.backward.max, dense_ba ? dense_n : 0,
                    f.backward.mean, f.backward.rms, f.backward.samples, e, n);
}

SurfaceMesh read(const std::string& path) {
  SurfaceMesh m;
  if (!CGAL::IO::read_polygon_mesh(path, m) || !CGAL::is_triangle_mesh(m)) {
    std::fprintf(stderr, "cgal_metro: CGAL cannot read %s as a triangle mesh\n", path.c_str());
    std::exit(1);
  }
  round_to_float(m);
  return m;
}

}  // namespace

int main(int argc, char** argv) {
  std::size_t n = 1000000;
  unsigned faces = 2000;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--samples" && i + 1 < argc) n = std::stoul(argv[++i]);
    else if (a == "--faces" && i + 1 < argc) faces = static_cast<unsigned>(std::stoul(argv[++i]));
    else {
      std::fprintf(stderr, "usage: cgal_metro [--samples N] [--faces N]\n");
      return 2;
    }
  }
  const std::string dir = data_dir();
  if (!std::filesystem::exists(dir + "/horse.ply") || !std::filesystem::exists(dir + "/nefertiti-lowres.obj")) {
    const bool ci = std::getenv("CI") != nullptr;
    std::fprintf(stderr, "cgal_metro: %s/{horse.ply,nefertiti-lowres.obj} missing (set LAYERMESH_DATA)%s\n", dir.c_str(),
                 ci ? "; CI is set: failing" : "; skipping");
    return ci ? 1 : 77;
  }
  std::printf("%s, CGAL %s; %zu samples per direction, error bound 1e-4 of the diagonal\n", lm::version(),
              CGAL_VERSION_STR, n);
  try {
    // Pair 1: horse against a CGAL-simplified control.
    const SurfaceMesh horse = read(dir + "/horse.ply");
    SurfaceMesh horse_control = horse;
    auto t0 = std::chrono::steady_clock::now();
    // A closed triangle mesh has 3F/2 edges: stop at the edge count of `faces` faces.
    SMS::Count_stop_predicate<SurfaceMesh> stop(3 * faces / 2);
    SMS::edge_collapse(horse_control, stop);
    horse_control.collect_garbage();
    std::printf("\nCGAL edge_collapse (Lindstrom-Turk) of the horse: %zu faces in %.1f s\n",
                std::size_t(horse_control.number_of_faces()), seconds_since(t0));
    compare_pair("horse vs CGAL control", horse, horse_control, n);

    // Pair 2: nefertiti against layermesh's own control.
    const SurfaceMesh nefertiti = read(dir + "/nefertiti-lowres.obj");
    const lm::Mesh lm_nefertiti = lm_mesh_of(nefertiti);
    lm::SimplifyOptions so;
    so.target_triangles = faces;
    so.flags |= LM_SIMPLIFY_NO_METRO;
    t0 = std::chrono::steady_clock::now();
    const lm::Simplified s = lm::simplify_injective(lm_nefertiti, so);
    std::printf("\nlm::simplify_injective of nefertiti: %llu triangles, %llu violations in %.1f s\n",
                (unsigned long long)s.report.triangles, (unsigned long long)s.report.violations, seconds_since(t0));
    std::size_t rejected = 0;
    const SurfaceMesh nef_control = surface_mesh_of(s.control, &rejected);
    compare_pair("nefertiti vs layermesh control", nefertiti, nef_control, n);

    // Pair 3: the analytic pair.
    const shapes::Soup sphere = shapes::sphere(24);
    const SurfaceMesh unit = surface_mesh_of(sphere), bigger = surface_mesh_of(shapes::scaled(sphere, 1.01f));
    compare_pair("sphere vs sphere x 1.01", unit, bigger, n);
    // The polyhedral distance differs from the spheres' 0.01 by at most the sagitta of the
    // largest face (1.01 (1 - cos t), t its angular circumradius < the octant's pi/2 / 24).
    const double sagitta = 1.01 * (1 - std::cos(3.14159265358979 / 2 / 24));
    const double h = PMP::bounded_error_Hausdorff_distance<CGAL::Sequential_tag>(unit, bigger, 1e-4 * diagonal(unit));
    char buf[200];
    std::snprintf(buf, sizeof buf, "CGAL's sphere distance %.6g is the analytic 0.01 within the sagitta %.3g", h, sagitta);
    check(std::fabs(h - 0.01) <= sagitta + 1e-4 * diagonal(unit), buf);

    // The CGAL round trip of layermesh's control.
    std::printf("\n== CGAL checks of layermesh's nefertiti control (%zu faces)\n", std::size_t(nef_control.number_of_faces()));
    check(rejected == 0, "Surface_mesh::add_face accepted every control triangle");
    check(CGAL::is_triangle_mesh(nef_control) && CGAL::is_closed(nef_control), "CGAL::is_closed");
    check(!PMP::does_self_intersect(nef_control), "PMP::does_self_intersect is false");
    check(PMP::is_outward_oriented(nef_control), "PMP::is_outward_oriented");
  } catch (const lm::Error& e) {
    std::fprintf(stderr, "cgal_metro: %s (%s)\n", e.what(), e.status_name());
    return 1;
  }
  if (failures) {
    std::printf("\ncgal_metro: %d check(s) FAILED\n", failures);
    return 1;
  }
  std::printf("\ncgal_metro: all checks passed\n");
  return 0;
}
