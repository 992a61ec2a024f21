#!/usr/bin/env bash
# CMake packaging check (run by scripts/test-all.sh):
#   1. configure + build the root CMake project into build/cmake (Release; CMake drives cargo),
#   2. ctest: the C ABI tests against the cargo-built library, the C++17 header check and the
#      C++ wrapper tests (tests/cpp, ASan + UBSan; examples/cpp/CMakeLists.txt), and
#      again with -DLAYERMESH_STATIC=ON (tests linked against liblayermesh.a),
#   3. cmake --install into build/install,
#   4. a downstream find_package(layermesh) project (tests/cmake_consumer) against the INSTALLED
#      tree, shared and static, checking that it really used the installed header and library,
#   5. the same main.c compiled directly with `cc $(pkg-config --cflags --libs layermesh)`,
#   6. both again from a copy of the install tree (the package and .pc file are relocatable).
# Prints "cmake_check: OK ..." as its last line on success. Any failure exits non-zero with a
# "cmake_check: FAILED: ..." line; failing C tests (ctest) are reported at the end, after the
# packaging checks have run.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
build=$root/build/cmake
prefix=$root/build/install
moved=$root/build/install-relocated
consumers=$root/build/cmake_consumer
jobs=$(nproc 2>/dev/null || echo 2)
# cargo's target directory for the library (the test command points it at the one it has built)
cargo_dir=${LAYERMESH_CARGO_TARGET_DIR:-$build/cargo}

step() { printf '\n==== cmake_check: %s\n' "$*"; }
fail() {
  echo "cmake_check: FAILED: $*" >&2
  exit 1
}

for tool in cmake cargo cc pkg-config; do
  command -v "$tool" >/dev/null || fail "$tool is not installed (pkg-config: apt-get install -y pkg-config)"
done

# The library a dynamically linked executable resolves layermesh to ("" if none).
resolved_layermesh() { ldd "$1" | awk '/liblayermesh/ { print $3 }'; }

# Checks that a consumer executable uses the layermesh of prefix $2 (shared) and runs.
check_shared_consumer() {
  local exe=$1 want_prefix=$2 lib
  lib=$(resolved_layermesh "$exe")
  [ -n "$lib" ] || fail "$exe is not linked against liblayermesh.so"
  case "$(realpath "$lib")" in
    "$(realpath "$want_prefix")"/*) ;;
    *) fail "$exe resolves liblayermesh.so to $lib, not to the installed tree $want_prefix" ;;
  esac
  readelf -d "$exe" | grep -q 'NEEDED.*\[liblayermesh\.so\]' ||
    fail "$exe records a path instead of liblayermesh.so in DT_NEEDED: $(readelf -d "$exe" | grep NEEDED)"
  echo "$exe -> $lib"
  "$exe"
}

# Checks that a CMake consumer build found the package, header and library under prefix $2.
check_cmake_consumer_tree() {
  local dir=$1 want_prefix=$2 found
  found=$(sed -n 's/^layermesh_DIR:PATH=//p' "$dir/CMakeCache.txt")
  [ "$(realpath "$found")" = "$(realpath "$want_prefix")/$libdir_rel/cmake/layermesh" ] ||
    fail "consumer in $dir found layermesh at '$found', not under $want_prefix"
  grep -q -- "$want_prefix/include" "$dir/compile_commands.json" ||
    fail "consumer in $dir does not compile with $want_prefix/include"
  if grep -q -- "$root/include" "$dir/compile_commands.json"; then
    fail "consumer in $dir compiles with the source tree's include/"
  fi
  echo "layermesh_DIR=$found"
}

step "configure $build"
cmake -S "$root" -B "$build" -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX="$prefix" \
  -DLAYERMESH_CARGO_TARGET_DIR="$cargo_dir"

step "build (cargo build --release --lib, C tests)"
cmake --build "$build" --parallel "$jobs"

# ctest failures (bugs the C tests find in the library) do not stop the packaging checks: they
# are reported, and make the script fail, at the end.
ctest_failures=()
run_ctest() {
  if ! (cd "$1" && ctest --output-on-failure); then
    ctest_failures+=("ctest in $1")
  fi
}

step "ctest"
run_ctest "$build"

step "ctest with -DLAYERMESH_STATIC=ON (C tests linked against liblayermesh.a; same cargo output)"
cmake -S "$root" -B "$build-static" -DCMAKE_BUILD_TYPE=Release -DLAYERMESH_STATIC=ON \
  -DLAYERMESH_CARGO_TARGET_DIR="$cargo_dir"
cmake --build "$build-static" --parallel "$jobs"
[ -z "$(resolved_layermesh "$build-static/layermesh_c_mesh")" ] || fail "the static build's tests load liblayermesh.so"
run_ctest "$build-static"

step "install into $prefix"
rm -rf "$prefix" "$moved" "$consumers"
cmake --install "$build" --prefix "$prefix"
pc_file=$(find "$prefix" -name layermesh.pc -path '*/pkgconfig/*' | head -n1)
[ -n "$pc_file" ] || fail "no layermesh.pc installed"
pc_dir=$(dirname "$pc_file")
libdir_rel=$(realpath --relative-to="$prefix" "$(dirname "$pc_dir")")
for f in "include/layermesh.h" "$libdir_rel/liblayermesh.so" "$libdir_rel/liblayermesh.a" \
  "$libdir_rel/cmake/layermesh/layermeshConfig.cmake" \
  "$libdir_rel/cmake/layermesh/layermeshConfigVersion.cmake" "$libdir_rel/pkgconfig/layermesh.pc"; do
  [ -f "$prefix/$f" ] || fail "not installed: $prefix/$f"
done
cmp -s "$root/include/layermesh.h" "$prefix/include/layermesh.h" || fail "installed header differs from include/"
(cd "$prefix" && find . -type f | sort)

# A consumer configured against the install prefix $2 into $1; extra cmake arguments follow.
configure_consumer() {
  local dir=$1 with_prefix=$2
  shift 2
  cmake -S "$root/tests/cmake_consumer" -B "$dir" -DCMAKE_BUILD_TYPE=Release \
    -DCMAKE_PREFIX_PATH="$with_prefix" -DCMAKE_EXPORT_COMPILE_COMMANDS=ON \
    -DCMAKE_FIND_USE_PACKAGE_REGISTRY=OFF "$@"
  cmake --build "$dir" --parallel "$jobs"
}

step "find_package consumer, shared library"
configure_consumer "$consumers/shared" "$prefix"
check_cmake_consumer_tree "$consumers/shared" "$prefix"
check_shared_consumer "$consumers/shared/consumer" "$prefix"

step "find_package consumer, static library (-DLAYERMESH_USE_STATIC=ON)"
configure_consumer "$consumers/static" "$prefix" -DLAYERMESH_USE_STATIC=ON
check_cmake_consumer_tree "$consumers/static" "$prefix"
[ -z "$(resolved_layermesh "$consumers/static/consumer")" ] || fail "the static consumer loads liblayermesh.so"
"$consumers/static/consumer"

step "pkg-config consumer"
pc_flags=$(PKG_CONFIG_PATH=$pc_dir pkg-config --cflags --libs layermesh)
pc_libdir=$(PKG_CONFIG_PATH=$pc_dir pkg-config --variable=libdir layermesh)
echo "pkg-config --cflags --libs layermesh: $pc_flags"
[ "$(PKG_CONFIG_PATH=$pc_dir pkg-config --modversion layermesh)" = "$(sed -n 's/^version *= *"\(.*\)"/\1/p' "$root/Cargo.toml" | head -n1)" ] ||
  fail "pkg-config --modversion differs from Cargo.toml"
# shellcheck disable=SC2086 # word splitting of pkg-config output is intended
cc -std=c99 -Wall -Wextra -pedantic -Werror "$root/tests/cmake_consumer/main.c" $pc_flags \
  -Wl,-rpath,"$pc_libdir" -o "$consumers/consumer_pkgconfig"
check_shared_consumer "$consumers/consumer_pkgconfig" "$prefix"

step "relocated install tree ($moved)"
cp -a "$prefix" "$moved"
configure_consumer "$consumers/relocated" "$moved"
check_cmake_consumer_tree "$consumers/relocated" "$moved"
check_shared_consumer "$consumers/relocated/consumer" "$moved"
moved_pc_dir=$moved/$libdir_rel/pkgconfig
# shellcheck disable=SC2046
cc -std=c99 -Wall -Wextra -pedantic -Werror "$root/tests/cmake_consumer/main.c" \
  $(PKG_CONFIG_PATH=$moved_pc_dir pkg-config --cflags --libs layermesh) \
  -Wl,-rpath,"$(PKG_CONFIG_PATH=$moved_pc_dir pkg-config --variable=libdir layermesh)" \
  -o "$consumers/consumer_pkgconfig_relocated"
check_shared_consumer "$consumers/consumer_pkgconfig_relocated" "$moved"

echo
if [ ${#ctest_failures[@]} -gt 0 ]; then
  echo "cmake_check: FAILED: ${ctest_failures[*]} (see the output above); the build, install, find_package consumers (shared, static, relocated) and pkg-config consumers passed" >&2
  exit 1
fi
echo "cmake_check: OK: cmake build + ctest, install to $prefix, find_package consumers (shared, static, relocated) and pkg-config consumers all passed"
