#!/usr/bin/env bash
# The Blender add-on test: builds the zip (with the installed layermesh package in it) and runs
# bindings/blender/tests/test_addon.py in headless Blender with a throw-away user config and
# scripts directory under target/, so ~/.config/blender is not touched. Exits non-zero on any
# failure (--python-exit-code). Needs `pip install ./bindings/python` and Blender >= 3.4.
set -euo pipefail
cd "$(dirname "$0")/../../.."
out=target/blender
rm -rf "$out/user" && mkdir -p "$out/user"
python3 bindings/blender/build_zip.py -o "$out/layermesh_blender.zip"
BLENDER_USER_SCRIPTS="$PWD/$out/user/scripts" BLENDER_USER_CONFIG="$PWD/$out/user/config" \
  blender -b --factory-startup --python-exit-code 1 \
  --python bindings/blender/tests/test_addon.py -- "$out/layermesh_blender.zip"
