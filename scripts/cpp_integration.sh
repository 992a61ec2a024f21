#!/usr/bin/env bash
# C++ integrations (issue 22), run by scripts/test-all.sh after scripts/cmake_check.sh:
#   1. configure the root CMake project into build/cpp-integration (Release) with
#      LAYERMESH_BUILD_EXAMPLES=ON and LAYERMESH_REQUIRE_EXAMPLES=ON (OpenMesh, CGAL, Eigen and
#      clang++ must be installed: apt-get install libcgal-dev libopenmesh-dev libeigen3-dev clang);
#   2. build: the Rust library (cargo, reusing cmake_check's target directory: the test command
#      points both at its own target/; alone they share build/cmake/cargo
#      unless LAYERMESH_CARGO_TARGET_DIR says otherwise; the two never run at the same time),
#      the wrapper tests (g++ and clang++, ASan + UBSan), openmesh_layered, cgal_metro (one
#      release build of each CGAL translation unit), simplify_peers and metro_overhead;
#   3. ctest -L integration: the wrapper tests, both examples on the real meshes, simplify_peers
#      on one small mesh and metro_overhead once.
# Prints "cpp_integration: OK ..." with the time taken as its last line on success.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
build=$root/build/cpp-integration
jobs=$(nproc 2>/dev/null || echo 2)
cargo_dir=${LAYERMESH_CARGO_TARGET_DIR:-$root/build/cmake/cargo}
start=$(date +%s)

step() { printf '\n==== cpp_integration: %s\n' "$*"; }

for tool in cmake cargo c++ clang++; do
  command -v "$tool" >/dev/null || { echo "cpp_integration: FAILED: $tool is not installed" >&2; exit 1; }
done

step "configure $build (LAYERMESH_BUILD_EXAMPLES=ON, cargo target dir $cargo_dir)"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DLAYERMESH_BUILD_EXAMPLES=ON \
  -DLAYERMESH_REQUIRE_EXAMPLES=ON -DLAYERMESH_CARGO_TARGET_DIR="$cargo_dir"

step "build"
build_start=$(date +%s)
cmake --build "$build" --parallel "$jobs"
build_seconds=$(($(date +%s) - build_start))

step "ctest -L integration"
test_start=$(date +%s)
# -V: the examples print every figure they assert (CGAL intervals, means, hand-over times); the
# CI log keeps them.
(cd "$build" && ctest -L integration -V --output-on-failure)
test_seconds=$(($(date +%s) - test_start))

echo
echo "cpp_integration: OK: wrapper tests (g++, clang++, -fno-exceptions; ASan+UBSan), openmesh_layered, cgal_metro, simplify_peers and metro_overhead passed (build ${build_seconds} s, ctest ${test_seconds} s, total $(($(date +%s) - start)) s)"
