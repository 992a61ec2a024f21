#!/usr/bin/env bash
# The one test command (README "Testing"): installs what it needs on a fresh Debian machine
# with the Rust toolchain, then runs every check. CI runs exactly this (.ci/run).
set -euo pipefail
cd "$(dirname "$0")/.."

# Each step prints the seconds the previous one took, so CI logs show where the time goes.
run_start=$(date +%s)
step_start=$run_start
step_name=""
step() {
  local now
  now=$(date +%s)
  [ -z "$step_name" ] || printf '==== %s: %d s (total %d s)\n' "$step_name" $((now - step_start)) $((now - run_start))
  step_name="$*"
  step_start=$now
  printf '\n==== %s\n' "$*"
}

# The real meshes (README "Prerequisites"): checked first, so a missing folder is one clear
# message now rather than skipped tests and an export check failing half an hour later.
data="${LAYERMESH_DATA:-../shared/data}"
for f in horse.ply nefertiti-lowres.obj bun_zipper.ply smpl_human_man.obj CesiumMan.glb cmu_01_01.bvh; do
  if [ ! -f "$data/$f" ]; then
    echo "test-all.sh: the test meshes are missing: $data/$f not found (looked in ${LAYERMESH_DATA:+LAYERMESH_DATA=}$data, relative to $(pwd)); set LAYERMESH_DATA to the folder holding them (README \"Prerequisites\")" >&2
    exit 1
  fi
done
export LAYERMESH_DATA="$(cd "$data" && pwd)"

step "system packages"
need=()
command -v cmake >/dev/null || need+=(cmake)
command -v valgrind >/dev/null || need+=(valgrind)
command -v pkg-config >/dev/null || need+=(pkg-config)
command -v c++ >/dev/null || need+=(g++)
command -v npm >/dev/null || need+=(npm)
command -v blender >/dev/null || need+=(blender)
# Debian's Blender imports glTF with numpy (its own dependency list leaves it out).
dpkg -s python3-numpy >/dev/null 2>&1 || need+=(python3-numpy)
# The C++ integrations (scripts/cpp_integration.sh): CGAL (with Eigen), OpenMesh, clang++.
for pkg in libcgal-dev libopenmesh-dev libeigen3-dev; do
  dpkg -s "$pkg" >/dev/null 2>&1 || need+=("$pkg")
done
command -v clang++ >/dev/null || need+=(clang)
if [ ${#need[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need[@]}"
fi

step "python packages"
python3 -m pip install --quiet --disable-pip-version-check numpy pytest pymeshlab trimesh dask distributed

step "format and lints"
cargo fmt --all -- --check
cargo clippy --release --all-targets -- -D warnings

step "build"
cargo build --release

# Both CMake scripts drive cargo into the target directory just built, so the library is not
# compiled a second time. `cargo test` reuses this build too: Cargo.toml turns on in the
# library's dependencies the features its dev-dependencies need (until then `cargo test` built
# the library again, 76 s measured, and the steps after it had to rebuild theirs).
export LAYERMESH_CARGO_TARGET_DIR="$PWD/target"

step "cmake build, install, find_package and pkg-config consumers"
bash scripts/cmake_check.sh

step "C++ wrapper, OpenMesh and CGAL examples (ctest -L integration)"
bash scripts/cpp_integration.sh

# The Python package is installed here: its setup.py runs `cargo build --release --lib` into
# the same target/, which the build above has made current. The installed package holds its own
# copy of the library; its tests run after the other pytest step below.
step "python package: pip install ./bindings/python"
t0=$(date +%s)
python3 -m pip install --quiet --disable-pip-version-check ./bindings/python
echo "pip install ./bindings/python took $(( $(date +%s) - t0 )) s"

step "rust tests, C ABI tests under valgrind, header drift"
LM_VALGRIND=1 cargo test --release

step "nightly toolchain and cargo-fuzz (fuzzing, sanitizers)"
t0=$(date +%s)
if ! cargo +nightly --version >/dev/null 2>&1; then
  rustup toolchain install nightly --profile minimal
fi
if ! cargo +nightly fuzz --version >/dev/null 2>&1; then
  cargo install cargo-fuzz --locked
fi
echo "nightly and cargo-fuzz ready in $(( $(date +%s) - t0 )) s"

step "fuzzing: every target for 30 s (scripts/fuzz.sh)"
t0=$(date +%s)
bash scripts/fuzz.sh 30
echo "fuzzing took $(( $(date +%s) - t0 )) s"

step "C ABI tests under AddressSanitizer and UBSan (scripts/sanitizers.sh)"
t0=$(date +%s)
bash scripts/sanitizers.sh
echo "sanitizers took $(( $(date +%s) - t0 )) s"

step "metro cross-check against pymeshlab"
LAYERMESH_BIN="$PWD/target/release/layermesh" python3 -m pytest -q -s tests/python

step "python package tests (bindings/python/tests, with layermesh.batch on a Dask LocalCluster; installed before cargo test)"
t0=$(date +%s)
LAYERMESH_BIN="$PWD/target/release/layermesh" python3 -m pytest -q bindings/python/tests
echo "python package tests took $(( $(date +%s) - t0 )) s"

# The add-on zip carries the package installed above (and its library); the test runs both
# operators on nefertiti-lowres in headless Blender and measures them against the library.
step "Blender add-on: zip, install, both operators, Metro against the rebuild"
t0=$(date +%s)
bash bindings/blender/tests/run.sh
echo "blender add-on test took $(( $(date +%s) - t0 )) s"

step "glTF exports: Khronos validator (npm) and Blender headless import"
bash scripts/export_checks.sh

step "all checks passed"
printf 'in %d s\n' $(($(date +%s) - run_start))
