// Tests of include/layermesh.hpp (CTest: cpp_wrapper, built with -Wall -Wextra -Werror -pedantic
// and run under AddressSanitizer + UBSan; also compiled with clang++ when it is installed).
// Every check compares the wrapper with the C ABI or with an analytic figure.
#include <layermesh.hpp>

#include "../../examples/cpp/shapes.hpp"
#include "check.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

namespace {

// Move-only, pointer-sized, nothrow-movable handles.
template <class H>
constexpr bool handle_ok() {
  return sizeof(H) == sizeof(void*) && !std::is_copy_constructible_v<H> && !std::is_copy_assignable_v<H> &&
         std::is_nothrow_move_constructible_v<H> && std::is_nothrow_move_assignable_v<H> &&
         std::is_nothrow_destructible_v<H>;
}
static_assert(handle_ok<lm::Mesh>() && handle_ok<lm::Param>() && handle_ok<lm::Skeleton>() &&
                  handle_ok<lm::Motion>() && handle_ok<lm::Skin>() && handle_ok<lm::Detail>() &&
                  handle_ok<lm::Atlas>(),
              "handles are move-only pointers");
static_assert(std::is_base_of_v<std::exception, lm::Error>, "lm::Error is a std::exception");

lm::Mesh mesh_of(const shapes::Soup& s) { return lm::Mesh::create(s.xyz, s.indices); }

void options_have_the_c_defaults() {
  auto same = [](const auto& cpp, const auto& c) {
    return sizeof(cpp) == sizeof(c) && std::memcmp(&cpp, &c, sizeof c) == 0;
  };
  // Compare field-wise through memcmp of value-initialised copies (no padding surprises: the C
  // defaults are returned by value from the same function both ways).
  const LmMetroOptions m = lm_metro_options_default();
  const lm::MetroOptions mc;
  CHECK(same(static_cast<const LmMetroOptions&>(mc), m));
  const LmSimplifyOptions so = lm_simplify_options_default();
  const lm::SimplifyOptions soc;
  CHECK(soc.size == so.size && soc.fold_samples == so.fold_samples &&
        soc.max_normal_deviation_degrees == so.max_normal_deviation_degrees &&
        soc.min_triangle_quality == so.min_triangle_quality && soc.target_triangles == 0);
  const lm::ParamOptions po;
  CHECK(po.size == sizeof(LmParamOptions) && po.barycentric_tolerance == lm_param_options_default().barycentric_tolerance);
  const lm::ParamCheckOptions pc;
  CHECK(pc.fold_samples == lm_param_check_options_default().fold_samples && pc.seed == lm_param_check_options_default().seed);
  const lm::FitOptions fo;
  CHECK(fo.size == lm_fit_options_default().size);
  const lm::AtlasOptions ao;
  CHECK(ao.width == lm_atlas_options_default().width && ao.gutter_texels == lm_atlas_options_default().gutter_texels);
}

void create_packed_and_strided_agree() {
  const shapes::Soup s = shapes::sphere(6);
  // The same positions interleaved with a 4th float: stride 16 bytes.
  struct Vertex {
    float x, y, z, w;
  };
  std::vector<Vertex> interleaved(s.vertex_count());
  for (std::size_t i = 0; i < interleaved.size(); ++i)
    interleaved[i] = {s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2], -1.0f};
  const lm::Mesh a = lm::Mesh::create(s.xyz, s.indices);
  const lm::Mesh b = lm::Mesh::create(&interleaved[0].x, interleaved.size(), sizeof(Vertex), s.indices);
  CHECK(a.vertex_count() == s.vertex_count() && a.triangle_count() == s.triangle_count());
  CHECK(b.vertex_count() == s.vertex_count() && b.triangle_count() == s.triangle_count());
  std::vector<float> pa(3 * a.vertex_count()), pb(3 * b.vertex_count());
  a.copy_positions(pa);
  b.copy_positions(pb);
  CHECK(pa == s.xyz && pb == s.xyz);
  std::vector<uint32_t> t(3 * a.triangle_count());
  a.copy_triangles(t);
  CHECK(t == s.indices);
  const LmTopologyReport topo = a.topology();
  CHECK(topo.genus == 0 && topo.boundary_edges == 0 && topo.closed_components == 1);
  CHECK(topo.vertices == s.vertex_count() && topo.triangles == 8u * 36u);
}

void errors_carry_status_and_message() {
  const shapes::Soup s = shapes::sphere(2);
  std::vector<uint32_t> bad = s.indices;
  bad[7] = 9001;
  // Throwing form.
  bool thrown = false;
  try {
    (void)lm::Mesh::create(s.xyz, bad);
  } catch (const lm::Error& e) {
    thrown = true;
    CHECK(e.status() == LM_STATUS_INVALID_MESH);
    CHECK(std::string(e.status_name()) == "LM_STATUS_INVALID_MESH");
    CHECK(std::string(e.what()).find("lm_mesh_create") != std::string::npos);
    CHECK(std::string(e.what()).find("9001") != std::string::npos);
  }
  CHECK(thrown);
  // Non-throwing form: the same status and message.
  lm::Result<lm::Mesh> r = lm::Mesh::try_create(s.xyz, bad);
  CHECK(!r.ok() && !r && r.status() == LM_STATUS_INVALID_MESH);
  CHECK(r.message().find("9001") != std::string::npos);
  CHECK(!r->get());  // no handle on failure
  // value() of a failure throws lm::Error.
  thrown = false;
  try {
    (void)std::move(r).value();
  } catch (const lm::Error& e) {
    thrown = e.status() == LM_STATUS_INVALID_MESH;
  }
  CHECK(thrown);
  // A count that is not a multiple of 3 is caught by the wrapper.
  const std::vector<uint32_t> ragged(s.indices.begin(), s.indices.end() - 1);
  lm::Result<lm::Mesh> q = lm::Mesh::try_create(s.xyz, ragged);
  CHECK(q.status() == LM_STATUS_INVALID_ARGUMENT && q.message().find("multiple of 3") != std::string::npos);
  // A NaN coordinate.
  std::vector<float> nan_xyz = s.xyz;
  nan_xyz[4] = std::nanf("");
  CHECK(lm::Mesh::try_create(nan_xyz, s.indices).status() == LM_STATUS_INVALID_ARGUMENT);
  // Loading a missing file.
  lm::Result<lm::Mesh> missing = lm::Mesh::try_load("target/no-such-file.obj");
  CHECK(missing.status() == LM_STATUS_IO && missing.message().find("no-such-file") != std::string::npos);
}

void buffers_too_small_are_untouched() {
  const lm::Mesh m = mesh_of(shapes::sphere(3));
  std::vector<float> small(3 * m.vertex_count() - 1, 42.0f);
  lm::Result<void> r = m.try_copy_positions(small);
  CHECK(r.status() == LM_STATUS_BUFFER_TOO_SMALL);
  CHECK(std::all_of(small.begin(), small.end(), [](float v) { return v == 42.0f; }));
  bool thrown = false;
  try {
    m.copy_triangles(lm::Span<uint32_t>());
  } catch (const lm::Error& e) {
    thrown = e.status() == LM_STATUS_NULL_ARGUMENT || e.status() == LM_STATUS_BUFFER_TOO_SMALL;
  }
  CHECK(thrown);
}

void moves_transfer_ownership() {
  lm::Mesh a = mesh_of(shapes::sphere(2));
  LmMesh* raw = a.get();
  lm::Mesh b = std::move(a);
  CHECK(!a && b.get() == raw);  // NOLINT(bugprone-use-after-move): the moved-from state is the test
  CHECK(a.vertex_count() == 0);  // the C functions accept NULL
  lm::Mesh c;
  c = std::move(b);
  CHECK(c.get() == raw && !b);
  c = mesh_of(shapes::sphere(1));  // the old handle is destroyed (ASan/valgrind: no leak)
  CHECK(c.vertex_count() == 6);
  LmMesh* released = c.release();
  CHECK(!c && released != nullptr);
  lm_mesh_destroy(released);
  c.reset();
}

void metro_matches_the_c_call_and_the_analytic_distance() {
  const shapes::Soup s = shapes::sphere(16);
  const lm::Mesh a = mesh_of(s);
  const lm::Mesh b = mesh_of(shapes::scaled(s, 1.01f));
  lm::MetroOptions o;
  o.face_samples = 100000;
  const LmMetroReport cpp = lm::metro(a, b, o);
  LmMetroReport c{};
  c.size = sizeof c;
  CHECK(lm_metro(a.get(), b.get(), &o, &c) == LM_STATUS_OK);
  CHECK(std::memcmp(&cpp, &c, sizeof c) == 0);  // bit-identical: the wrapper only forwards
  // Every vertex of a is at distance 0.01 along the radius from b's vertex; b's surface lies
  // within the sagitta (1.01 (1 - cos t), t the largest edge angle) inside its vertices.
  const double sag = 1.01 * (1.0 - std::cos(3.14159265358979 / 2 / 16 * 1.5));
  CHECK(cpp.forward.max <= 0.01 + 1e-6 && cpp.forward.max >= 0.01 - sag);
  CHECK(cpp.backward.max <= 0.01 + 1e-6 && cpp.backward.max >= 0.01 - sag);
  CHECK(cpp.forward.samples >= 100000 && cpp.hausdorff == std::max(cpp.forward.max, cpp.backward.max));
  // Bad options: Error with the C status.
  lm::MetroOptions bad;
  bad.flags = 0;
  lm::Result<LmMetroReport> r = lm::try_metro(a, b, bad);
  CHECK(r.status() == LM_STATUS_INVALID_ARGUMENT && r.message().find("lm_metro") != std::string::npos);
}

void progress_callables() {
  const shapes::Soup s = shapes::sphere(12);
  const lm::Mesh a = mesh_of(s);
  const lm::Mesh b = mesh_of(shapes::scaled(s, 1.02f));
  lm::MetroOptions o;
  o.face_samples = 200000;
  // A void lambda capturing state: monotone fractions ending at exactly 1.
  std::vector<float> seen;
  const LmMetroReport r = lm::metro(a, b, o, [&](float f) { seen.push_back(f); });
  CHECK(!seen.empty() && seen.back() == 1.0f && std::is_sorted(seen.begin(), seen.end()));
  CHECK(r.forward.samples > 0);
  // The options passed in are not modified (the callable goes into a copy).
  CHECK(o.progress == nullptr && o.progress_user == nullptr);
  // bool true cancels: LM_STATUS_CANCELLED.
  int calls = 0;
  lm::Result<LmMetroReport> c = lm::try_metro(a, b, o, [&](float) { return ++calls >= 1; });
  CHECK(c.status() == LM_STATUS_CANCELLED && calls >= 1);
  // A callable object (not a lambda) returning int.
  struct Counter {
    int n = 0;
    int operator()(float) { return ++n > 1000000 ? 1 : 0; }
  } counter;
  CHECK(lm::try_metro(a, b, o, counter).ok() && counter.n > 0);
  // An exception from the callable cancels the C call and reaches the caller.
  bool caught = false;
  try {
    (void)lm::metro(a, b, o, [](float f) {
      if (f > 0.0f) throw std::runtime_error("stop here");
    });
  } catch (const std::runtime_error& e) {
    caught = std::string(e.what()) == "stop here";
  }
  CHECK(caught);
  // The same through the try_ form: the caller's exception is not swallowed.
  caught = false;
  try {
    (void)lm::try_metro(a, b, o, [](float) -> bool { throw std::logic_error("mine"); });
  } catch (const std::logic_error&) {
    caught = true;
  }
  CHECK(caught);
  // A plain C callback in the options still works with the default NoProgress.
  lm::MetroOptions oc = o;
  int c_calls = 0;
  oc.progress = [](void* user, float) {
    ++*static_cast<int*>(user);
    return 0;
  };
  oc.progress_user = &c_calls;
  CHECK(lm::try_metro(a, b, oc).ok() && c_calls > 0);
}

void param_build_copy_rebuild() {
  const lm::Mesh control = mesh_of(shapes::sphere(4));
  const shapes::Soup fine =
      shapes::sphere(24, [](double x, double y, double z) { return 1.0 + 0.03 * std::sin(5 * x) * std::cos(4 * y + z); });
  const lm::Mesh detail = mesh_of(fine);
  LmParamReport report = {};
  report.size = sizeof report;
  std::vector<float> seen;
  const lm::Param p = lm::Param::build(control, detail, lm::ParamOptions(), &report, [&](float f) { seen.push_back(f); });
  CHECK(p.point_count() == fine.vertex_count() && report.points == fine.vertex_count());
  CHECK(report.mapped == report.points && report.outside == 0);
  CHECK(!seen.empty() && seen.back() == 1.0f);
  // The arrays, float and double, and the C call agree.
  const std::size_t n = p.point_count();
  std::vector<uint32_t> tri(n), tri_c(n);
  std::vector<float> alpha(n), beta(n), d(n), d_c(n);
  std::vector<double> d64(n);
  std::vector<uint8_t> status(n);
  p.copy({tri, alpha, beta, d, status});
  p.copy_f64({{}, {}, {}, d64, {}});
  CHECK(lm_param_copy(p.get(), tri_c.data(), nullptr, nullptr, d_c.data(), nullptr, n) == LM_STATUS_OK);
  CHECK(tri == tri_c && d == d_c);
  double max_abs_d = 0, d_err = 0;
  for (std::size_t i = 0; i < n; ++i) {
    max_abs_d = std::max(max_abs_d, std::fabs(d64[i]));
    d_err = std::max(d_err, std::fabs(d64[i] - d[i]));
    CHECK(status[i] == LM_PARAM_STATUS_MAPPED && tri[i] < control.triangle_count());
    CHECK(alpha[i] >= -1e-6f && beta[i] >= -1e-6f && alpha[i] + beta[i] <= 1.0f + 1e-6f);
  }
  CHECK(std::fabs(max_abs_d - report.max_abs_d) < 1e-12 && d_err < 1e-6);
  // Rebuild over the control: the detail's positions to float rounding.
  std::vector<float> xyz(3 * n);
  p.rebuild(control, xyz);
  double err = 0;
  for (std::size_t i = 0; i < xyz.size(); ++i) err = std::max(err, double(std::fabs(xyz[i] - fine.xyz[i])));
  CHECK(err < 1e-5);
  // The check: injective (smooth bumps over a convex control).
  lm::ParamCheckOptions co;
  co.fold_samples = 20000;
  const LmParamCheckReport check = p.check(detail, co);
  CHECK(check.triangles == fine.triangle_count() && check.violations == 0 && check.fold_samples == 20000);
  CHECK(check.roundtrip_max_error < 1e-5);
  std::vector<uint8_t> flags(detail.triangle_count(), 0xff);
  p.check_triangles(detail, flags, co);
  CHECK(std::all_of(flags.begin(), flags.end(), [](uint8_t f) { return f == 0; }));
  // The stored control is the control.
  const lm::Mesh stored = p.control();
  CHECK(stored.vertex_count() == control.vertex_count() && stored.triangle_count() == control.triangle_count());
  // A deformed control with another vertex count is rejected.
  const lm::Mesh other = mesh_of(shapes::sphere(5));
  CHECK(p.try_rebuild(other, xyz).status() == LM_STATUS_INVALID_ARGUMENT);
  // Bare points with a stride of 16 bytes.
  std::vector<std::array<float, 4>> pts(n);
  for (std::size_t i = 0; i < n; ++i) pts[i] = {fine.xyz[3 * i], fine.xyz[3 * i + 1], fine.xyz[3 * i + 2], 0.0f};
  const lm::Param q = lm::Param::build_points(control, pts[0].data(), n, sizeof pts[0]);
  std::vector<uint32_t> tri_q(n);
  q.copy({tri_q, {}, {}, {}, {}});
  CHECK(tri_q == tri);
}

void simplify_injective_on_a_bumpy_sphere() {
  const shapes::Soup fine =
      shapes::sphere(20, [](double x, double y, double z) { return 1.0 + 0.05 * std::sin(3 * x + 2 * y) * z; });
  const lm::Mesh scan = mesh_of(fine);
  lm::SimplifyOptions o;
  o.target_triangles = 200;
  o.fold_samples = 10000;
  float last = -1.0f;
  const lm::Simplified s = lm::simplify_injective(scan, o, [&](float f) { last = f; });
  CHECK(last == 1.0f);
  CHECK(s.control && s.param);
  CHECK(s.report.triangles == s.control.triangle_count() && s.report.triangles <= 200 && s.report.triangles >= 150);
  CHECK(s.report.violations == 0 && s.report.mapped == fine.vertex_count());
  CHECK(s.param.point_count() == fine.vertex_count());
  CHECK(s.control.topology().genus == 0);
  // Without the parameterisation.
  const lm::Simplified t = lm::simplify_injective(scan, o, lm::NoProgress(), false);
  CHECK(t.control && !t.param && t.report.triangles == s.report.triangles);
  // No stopping criterion: an Error naming the function.
  lm::Result<lm::Simplified> r = lm::try_simplify_injective(scan, lm::SimplifyOptions());
  CHECK(r.status() == LM_STATUS_INVALID_ARGUMENT && r.message().find("lm_simplify_injective") != std::string::npos);
  CHECK(!r->control && !r->param);
}

void skeleton_from_arrays() {
  const int32_t parents[] = {-1, 0, 1};
  const char* const names[] = {"root", "spine", "head"};
  const double rotations[] = {0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1};
  const double translations[] = {0, 0, 0, 0, 1, 0, 0, 2, 0};
  const lm::Skeleton k = lm::Skeleton::create(parents, names, rotations, translations);
  CHECK(k.joint_count() == 3 && k.joint_parent(2) == 1 && k.joint_parent(0) == -1 && k.joint_parent(9) == -2);
  CHECK(std::string(k.joint_name(2)) == "head" && k.joint_name(3) == nullptr);
  std::array<double, 12> wr{};
  std::array<double, 9> wt{};
  k.world({}, {}, wr, wt);
  CHECK(wt[7] == 3.0 && wt[4] == 1.0 && wr[3] == 1.0);  // translations accumulate in the bind pose
  std::array<double, 3> too_small{};
  CHECK(k.try_world({}, {}, wr, too_small).status() == LM_STATUS_BUFFER_TOO_SMALL);
  // Mismatched spans are caught before the C call.
  const double short_rotations[] = {0, 0, 0, 1};
  CHECK(lm::Skeleton::try_create(parents, names, short_rotations, translations).status() == LM_STATUS_INVALID_ARGUMENT);
  // A cycle is the C library's error.
  const int32_t cycle[] = {1, 0, -1};
  lm::Result<lm::Skeleton> r = lm::Skeleton::try_create(cycle, {}, rotations, translations);
  CHECK(r.status() == LM_STATUS_INVALID_ARGUMENT && r.message().find("lm_skeleton_create") != std::string::npos);
}

void skin_detail_atlas_fit() {
  // A two-joint chain inside the unit sphere, bone-heat weights, the bind pose.
  const shapes::Soup ctrl = shapes::sphere(6);
  const lm::Mesh control = mesh_of(ctrl);
  const int32_t parents[] = {-1, 0};
  const double rotations[] = {0, 0, 0, 1, 0, 0, 0, 1};
  const double translations[] = {0, -0.5, 0, 0, 1, 0};
  const lm::Skeleton k = lm::Skeleton::create(parents, {}, rotations, translations);
  CHECK(std::string(k.joint_name(1)) == "joint_1");
  const lm::Skin skin = lm::Skin::create_automatic(k, control);
  CHECK(skin.vertex_count() == ctrl.vertex_count());
  std::vector<uint32_t> joints(4 * skin.vertex_count());
  std::vector<float> weights(4 * skin.vertex_count());
  skin.copy_weights(joints, weights);
  bool sums = true;
  for (std::size_t v = 0; v < skin.vertex_count(); ++v)
    sums = sums && std::fabs(weights[4 * v] + weights[4 * v + 1] + weights[4 * v + 2] + weights[4 * v + 3] - 1) < 1e-5;
  CHECK(sums);
  std::vector<float> posed(3 * skin.vertex_count());
  skin.pose(rotations, translations, LM_SKINNING_LINEAR, posed);
  double bind_err = 0;
  for (std::size_t i = 0; i < posed.size(); ++i) bind_err = std::max(bind_err, double(std::fabs(posed[i] - ctrl.xyz[i])));
  CHECK(bind_err < 1e-5);  // the bind pose skins to the bind mesh
  CHECK(skin.skeleton().joint_count() == 2 && skin.control().vertex_count() == ctrl.vertex_count());
  // Weights from arrays: every vertex on joint 0.
  std::vector<uint32_t> j0(4 * ctrl.vertex_count(), 0);
  std::vector<float> w0(4 * ctrl.vertex_count(), 0.0f);
  for (std::size_t v = 0; v < ctrl.vertex_count(); ++v) w0[4 * v] = 1.0f;
  CHECK(lm::Skin::try_create(k, control, j0, w0).ok());
  CHECK(lm::Skin::try_create(k, control, j0, lm::Span<const float>(w0.data(), 4)).status() == LM_STATUS_INVALID_ARGUMENT);
  // The exact detail of a bumpy sphere over the control, animated in the bind pose.
  const shapes::Soup fine = shapes::sphere(12, [](double x, double, double) { return 1.0 + 0.02 * x; });
  const lm::Mesh detail_mesh = mesh_of(fine);
  const lm::Param p = lm::Param::build(control, detail_mesh);
  const lm::Detail detail = lm::Detail::from_param(p, detail_mesh);
  CHECK(detail.vertex_count() == fine.vertex_count() && detail.triangle_count() == fine.triangle_count());
  std::vector<uint32_t> dt(3 * detail.triangle_count());
  detail.copy_triangles(dt);
  CHECK(dt == fine.indices);
  std::vector<float> frame(3 * detail.vertex_count());
  detail.animate_frame(skin, rotations, translations, LM_SKINNING_DUAL_QUATERNION, frame);
  double frame_err = 0;
  for (std::size_t i = 0; i < frame.size(); ++i) frame_err = std::max(frame_err, double(std::fabs(frame[i] - fine.xyz[i])));
  CHECK(frame_err < 1e-4);
  // An atlas of the control: three UVs per triangle in [0, 1].
  const lm::Atlas atlas = lm::Atlas::generate(control);
  CHECK(atlas.triangle_count() == control.triangle_count() && atlas.chart_count() >= 1);
  std::vector<float> uvs(6 * atlas.triangle_count());
  atlas.copy_uvs(uvs);
  CHECK(std::all_of(uvs.begin(), uvs.end(), [](float u) { return u >= 0.0f && u <= 1.0f; }));
  // A fit of the control to the bumpy sphere (converged or not, the outputs are there).
  lm::FitOptions fo;
  const lm::Result<lm::Fitted> fitted = lm::try_fit_mesh(control, detail_mesh, fo);
  CHECK(fitted.ok() && fitted->mesh.vertex_count() == control.vertex_count() && fitted->report.iterations > 0);
}

void spans_from_containers() {
  std::vector<float> v{1, 2, 3};
  const std::vector<float>& cv = v;
  float raw[4] = {0, 0, 0, 0};
  std::array<uint32_t, 2> arr{{7, 8}};
  lm::Span<float> a = v;
  lm::Span<const float> b = cv;
  lm::Span<const float> c = a;  // const from mutable
  lm::Span<float> d = raw;
  lm::Span<const uint32_t> e = arr;
  CHECK(a.size() == 3 && b.data() == v.data() && c.size() == 3 && d.size() == 4 && e[1] == 8);
  static_assert(!std::is_convertible_v<lm::Span<const float>, lm::Span<float>>, "no const_cast");
}

}  // namespace

int main() {
  std::printf("%s, ABI %u (header %d)\n", lm::version(), lm_abi_version(), LM_ABI_VERSION);
  CHECK(lm::abi_compatible());
  options_have_the_c_defaults();
  create_packed_and_strided_agree();
  errors_carry_status_and_message();
  buffers_too_small_are_untouched();
  moves_transfer_ownership();
  metro_matches_the_c_call_and_the_analytic_distance();
  progress_callables();
  param_build_copy_rebuild();
  simplify_injective_on_a_bumpy_sphere();
  skeleton_from_arrays();
  skin_detail_atlas_fit();
  spans_from_containers();
  if (failures) {
    std::fprintf(stderr, "cpp_wrapper: %d check(s) failed\n", failures);
    return 1;
  }
  std::printf("cpp_wrapper: all checks passed\n");
  return 0;
}
