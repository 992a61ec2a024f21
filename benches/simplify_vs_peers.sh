#!/usr/bin/env bash
# Simplification beside peers (issue 4): builds the C++ peers (examples/cpp/simplify_peers.cpp,
# CGAL + OpenMesh) with CMake into target/peer-bench, then runs
#   cargo bench --bench simplify_vs_peers -- --peers target/peer-bench/simplify_peers ARGS...
#
#   bash benches/simplify_vs_peers.sh [MESH] [--faces 504] [--runs 3] [--threads N] [--keep DIR]
#
# MESH defaults to horse.ply in $LAYERMESH_DATA or ../shared/data. Needs cmake, a C++17
# compiler, libcgal-dev, libeigen3-dev and libopenmesh-dev (Debian 12: CGAL 5.5.1, OpenMesh 9);
# LAYERMESH_PEER_BUILD overrides the build directory.
set -euo pipefail
cd "$(dirname "$0")/.."
build=${LAYERMESH_PEER_BUILD:-target/peer-bench}
hint="needs cmake, g++, libcgal-dev, libeigen3-dev, libopenmesh-dev (apt-get install -y cmake g++ libcgal-dev libeigen3-dev libopenmesh-dev)"
command -v cmake >/dev/null || { echo "simplify_vs_peers.sh: cmake not found; $hint" >&2; exit 1; }
mkdir -p "$build"
start=$(date +%s%N)
cmake -S . -B "$build" -DCMAKE_BUILD_TYPE=Release -DLAYERMESH_BUILD_PEER_BENCH=ON -DLAYERMESH_BUILD_TESTS=OFF >"$build/configure.log" 2>&1 ||
  { cat "$build/configure.log" >&2; echo "simplify_vs_peers.sh: CMake configure failed; $hint" >&2; exit 1; }
cmake --build "$build" --target simplify_peers --parallel "$(nproc 2>/dev/null || echo 2)" ||
  { echo "simplify_vs_peers.sh: building simplify_peers failed; $hint" >&2; exit 1; }
ms=$((($(date +%s%N) - start) / 1000000))
printf 'simplify_vs_peers.sh: %s/simplify_peers ready (configure + build %d.%03d s)\n' "$build" $((ms / 1000)) $((ms % 1000)) >&2
exec cargo bench --bench simplify_vs_peers -- --peers "$build/simplify_peers" "$@"
