#!/usr/bin/env bash
# The exported .glb files checked with the real tools (issues 7 and 8): writes the sample scenes
# (examples/export_sample.rs), the CLI's animations of the real data and the pipeline's exports
# (the quick demo, horse.ply, SMPL with CesiumMan; their report figures checked by
# scripts/check_pipeline_reports.py) into target/gltf-check, then runs scripts/check_gltf.sh on
# them (Khronos glTF validator: 0 errors; Blender headless import: armature, meshes and action
# as in the file). Needs target/release/layermesh built.
set -euo pipefail
cd "$(dirname "$0")/.."
data="${LAYERMESH_DATA:-../shared/data}"
if [ ! -f "$data/CesiumMan.glb" ] || [ ! -f "$data/cmu_01_01.bvh" ]; then
  echo "export checks: $data/CesiumMan.glb or cmu_01_01.bvh is missing (set LAYERMESH_DATA)" >&2
  exit 1
fi
bin=target/release/layermesh
out=target/gltf-check
rm -rf "$out" && mkdir -p "$out/work"

cargo run --release --quiet --example export_sample -- "$out/sample.glb" --variants
# CesiumMan's own walk, and the CMU clip retargeted onto it.
$bin animate --model "$data/CesiumMan.glb" --motion "$data/CesiumMan.glb" -o "$out/walk.glb"
$bin animate --model "$data/CesiumMan.glb" --motion "$data/cmu_01_01.bvh" --step 4 --dqs -o "$out/cmu.glb"
# The layered model: a 2,500-triangle control mesh of CesiumMan, its detail baked into a map,
# rebuilt at level 3 and skinned with the CMU clip; and the exact detail through the param.
$bin simplify "$data/CesiumMan.glb" --weld --unconstrained --faces 2500 --no-metro --fold-samples 0 \
  -o "$out/work/control.obj" --param "$out/work/cesium.lmp" > /dev/null
$bin bake "$out/work/control.obj" "$data/CesiumMan.glb" --weld --size 1024 -o "$out/work/disp.png" > /dev/null
$bin animate --model "$data/CesiumMan.glb" --control "$out/work/control.obj" --displacement "$out/work/disp.png" \
  --level 3 --motion "$data/cmu_01_01.bvh" --frames 0:1200 --step 8 -o "$out/layered_map.glb"
$bin animate --model "$data/CesiumMan.glb" --detail "$data/CesiumMan.glb" --param "$out/work/cesium.lmp" \
  --motion "$data/cmu_01_01.bvh" --frames 0:1200 --step 8 -o "$out/layered_exact.glb"
$bin animate --model "$data/CesiumMan.glb" --control "$out/work/control.obj" --auto-weights \
  --motion "$data/CesiumMan.glb" -o "$out/auto_weights.glb"
# The pipeline (issue 8): the quick demo both ways, the horse without a template and the SMPL
# body with CesiumMan as the template; their report figures checked, their .glb files validated.
$bin demo --quick -o "$out/work/demo" > /dev/null
$bin pipeline --scan "$data/horse.ply" --up z -o "$out/work/horse" > /dev/null
$bin pipeline --scan "$data/smpl_human_man.obj" --template "$data/CesiumMan.glb" -o "$out/work/smpl" > /dev/null
python3 scripts/check_pipeline_reports.py "$out/work/demo/no-template" "$out/work/demo/template" "$out/work/demo/views" \
  "$out/work/horse" "$out/work/smpl"
for run in demo/no-template demo/template demo/views horse smpl; do
  for f in model layered; do cp "$out/work/$run/$f.glb" "$out/pipeline_${run//\//_}_$f.glb"; done
done
bash scripts/check_gltf.sh "$out"
