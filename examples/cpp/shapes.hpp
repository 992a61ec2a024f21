// shapes.hpp: procedural test surfaces for the C++ examples and tests (no data files needed).
#ifndef LAYERMESH_EXAMPLES_SHAPES_HPP
#define LAYERMESH_EXAMPLES_SHAPES_HPP

#include <array>
#include <cmath>
#include <cstdint>
#include <functional>
#include <map>
#include <vector>

namespace shapes {

struct Soup {
  std::vector<float> xyz;         // packed x, y, z per vertex
  std::vector<uint32_t> indices;  // 3 per triangle, outward (counter-clockwise) orientation
  std::size_t vertex_count() const { return xyz.size() / 3; }
  std::size_t triangle_count() const { return indices.size() / 3; }
};

// A sphere of 8 n^2 triangles: the octahedron's faces split into n^2 triangles each, every
// vertex pushed out to radius(direction) along its unit direction (1 = the unit sphere).
inline Soup sphere(unsigned n, const std::function<double(double, double, double)>& radius = nullptr) {
  Soup s;
  std::map<std::array<int, 3>, uint32_t> index;
  auto vertex = [&](int x, int y, int z) {
    const std::array<int, 3> key{x, y, z};
    auto it = index.find(key);
    if (it != index.end()) return it->second;
    const double l = std::sqrt(double(x) * x + double(y) * y + double(z) * z);
    const double ux = x / l, uy = y / l, uz = z / l;
    const double r = radius ? radius(ux, uy, uz) : 1.0;
    const uint32_t i = static_cast<uint32_t>(s.xyz.size() / 3);
    s.xyz.push_back(static_cast<float>(r * ux));
    s.xyz.push_back(static_cast<float>(r * uy));
    s.xyz.push_back(static_cast<float>(r * uz));
    index.emplace(key, i);
    return i;
  };
  const int N = static_cast<int>(n);
  for (int sx = -1; sx <= 1; sx += 2)
    for (int sy = -1; sy <= 1; sy += 2)
      for (int sz = -1; sz <= 1; sz += 2) {
        auto v = [&](int a, int b) { return vertex(sx * a, sy * b, sz * (N - a - b)); };
        auto tri = [&](uint32_t p, uint32_t q, uint32_t r) {
          const float* P = &s.xyz[3 * p];
          const float* Q = &s.xyz[3 * q];
          const float* R = &s.xyz[3 * r];
          const double ux = Q[0] - P[0], uy = Q[1] - P[1], uz = Q[2] - P[2];
          const double wx = R[0] - P[0], wy = R[1] - P[1], wz = R[2] - P[2];
          const double cx = uy * wz - uz * wy, cy = uz * wx - ux * wz, cz = ux * wy - uy * wx;
          const double dot = cx * (P[0] + Q[0] + R[0]) + cy * (P[1] + Q[1] + R[1]) + cz * (P[2] + Q[2] + R[2]);
          if (dot < 0) std::swap(q, r);
          s.indices.insert(s.indices.end(), {p, q, r});
        };
        for (int a = 0; a < N; ++a)
          for (int b = 0; a + b < N; ++b) {
            tri(v(a, b), v(a + 1, b), v(a, b + 1));
            if (a + b + 2 <= N) tri(v(a + 1, b), v(a + 1, b + 1), v(a, b + 1));
          }
      }
  return s;
}

// The same soup with every coordinate multiplied by `factor`.
inline Soup scaled(Soup s, float factor) {
  for (float& c : s.xyz) c *= factor;
  return s;
}

}  // namespace shapes

#endif
