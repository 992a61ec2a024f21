// include/layermesh.hpp built with -fno-exceptions (CTest: cpp_wrapper_noexcept): only the
// try_ forms exist, lm::Result carries the status and message, progress callables still work.
#include <layermesh.hpp>

#include "../../examples/cpp/shapes.hpp"
#include "check.hpp"

#include <cstdio>
#include <string>
#include <vector>

static_assert(LM_HPP_EXCEPTIONS == 0, "this test is built with -fno-exceptions");

int main() {
  const shapes::Soup s = shapes::sphere(10);
  lm::Result<lm::Mesh> a = lm::Mesh::try_create(s.xyz, s.indices);
  const shapes::Soup big = shapes::scaled(s, 1.01f);
  lm::Result<lm::Mesh> b = lm::Mesh::try_create(big.xyz, big.indices);
  CHECK(a.ok() && b.ok() && a->vertex_count() == s.vertex_count());

  lm::MetroOptions o;
  o.face_samples = 50000;
  int calls = 0;
  lm::Result<LmMetroReport> r = lm::try_metro(*a, *b, o, [&](float) { ++calls; });
  CHECK(r.ok() && calls > 0 && r->forward.max > 0.009 && r->forward.max <= 0.0100001);

  lm::Result<LmMetroReport> cancelled = lm::try_metro(*a, *b, o, [](float) { return true; });
  CHECK(cancelled.status() == LM_STATUS_CANCELLED);

  std::vector<uint32_t> bad = s.indices;
  bad[0] = 123456;
  lm::Result<lm::Mesh> m = lm::Mesh::try_create(s.xyz, bad);
  CHECK(m.status() == LM_STATUS_INVALID_MESH && m.message().find("123456") != std::string::npos);

  lm::SimplifyOptions so;
  so.target_triangles = 100;
  so.fold_samples = 5000;
  lm::Result<lm::Simplified> simplified = lm::try_simplify_injective(*a, so);
  CHECK(simplified.ok() && simplified->report.triangles <= 100 && simplified->report.violations == 0);
  std::vector<float> out(3 * simplified->param.point_count());
  CHECK(simplified->param.try_rebuild(simplified->control, out).ok());

  std::vector<float> small(2);
  CHECK(a->try_copy_positions(small).status() == LM_STATUS_BUFFER_TOO_SMALL);
  if (failures) {
    std::fprintf(stderr, "cpp_wrapper_noexcept: %d check(s) failed\n", failures);
    return 1;
  }
  std::printf("cpp_wrapper_noexcept: all checks passed\n");
  return 0;
}
