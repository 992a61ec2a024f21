#!/usr/bin/env bash
# Checks every *.glb in the given directories with the real tools:
#   1. the Khronos glTF validator (npm gltf-validator 2.0.0-dev.3.10, installed into
#      target/gltf-tools on first use), through scripts/gltf_validate.js: any error fails;
#   2. Blender's glTF importer, headless, through scripts/blender_import_check.py: an import
#      error, or bones / mesh objects / actions / frame ranges that do not match the file, fail.
# Installs blender (and python3-numpy) with apt-get when blender is missing.
#
#     scripts/check_gltf.sh DIR...
#
# e.g. cargo run --release --example export_sample -- target/gltf-out/sample.glb --variants &&
#      scripts/check_gltf.sh target/gltf-out
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"

if [ $# -eq 0 ]; then
  echo "usage: $0 DIR..." >&2
  exit 2
fi

files=()
for dir in "$@"; do
  if [ ! -d "$dir" ]; then
    echo "$0: $dir is not a directory" >&2
    exit 2
  fi
  while IFS= read -r -d '' f; do
    files+=("$(cd "$(dirname "$f")" && pwd)/$(basename "$f")")
  done < <(find "$dir" -maxdepth 1 -type f -name '*.glb' -print0 | sort -z)
done
if [ ${#files[@]} -eq 0 ]; then
  echo "$0: no .glb files in $*" >&2
  exit 1
fi

# The validator.
validator_version=2.0.0-dev.3.10
tools="$root/target/gltf-tools"
installed="$(node -p "try { require('$tools/node_modules/gltf-validator/package.json').version } catch (e) { '' }")"
if [ "$installed" != "$validator_version" ]; then
  echo "==== installing gltf-validator@$validator_version into $tools"
  mkdir -p "$tools"
  npm install --silent --no-audit --no-fund --prefix "$tools" "gltf-validator@$validator_version"
fi

# Blender.
if ! command -v blender >/dev/null; then
  echo "==== installing blender"
  if [ "$(id -u)" = 0 ]; then SUDO=""; else SUDO="sudo"; fi
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq python3-numpy blender
fi

failed=0
workdir="$(mktemp -d)"
trap 'rm -rf "$workdir"' EXIT
for f in "${files[@]}"; do
  echo "==== $f"
  if ! GLTF_TOOLS="$tools" node "$root/scripts/gltf_validate.js" "$f"; then
    echo "FAIL: the validator reports errors in $f"
    failed=1
  fi
  # From a scratch directory: Blender writes nothing next to the sources or the files.
  log="$workdir/blender.log"
  if (cd "$workdir" && blender -b --factory-startup --python-exit-code 1 \
      --python "$root/scripts/blender_import_check.py" -- "$f") >"$log" 2>&1; then
    grep '^BLENDER_IMPORT_CHECK' "$log"
  else
    cat "$log"
    echo "FAIL: Blender's import of $f does not match the file"
    failed=1
  fi
done
if [ $failed -ne 0 ]; then
  echo "==== some checks failed"
  exit 1
fi
echo "==== ${#files[@]} file(s): validator and Blender checks passed"
