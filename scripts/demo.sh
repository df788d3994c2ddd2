#!/usr/bin/env bash
# The main job on the embedded default, end to end as far as the project reaches:
# synthetic 4D scenes -> shards -> validation -> contact sheet + point cloud -> loader batches -> Any4D forward
# -> a short training run (smoke preset: tiny model, 2 CPU processes) -> loss plot -> the trained checkpoint
# run on the preview batches; and a rerun recording of the demo clip (4D viewer, the viz extra).
set -euo pipefail
cd "$(dirname "$0")/.."
ANY4D_EXTRAS=test,viz bash scripts/setup.sh
source .venv/bin/activate
export PYOPENGL_PLATFORM=egl
out=${OUT_DIR:-out}
rm -rf "$out/synthetic" "$out/preview" "$out/preview_sensors" "$out/train" "$out/synthetic_clip0.rrd"
python3 -m datagen.convert --dataset synthetic --out "$out/synthetic" --workers 2 --no-progress
python3 -m datagen.validate "$out/synthetic"
shard=$(ls "$out"/synthetic/shards/*.tar | head -n 1)
python3 -m datagen.inspect "$shard" --out "$out/synthetic_sheet.png" --glb "$out/synthetic_cloud.glb"
python3 -m datagen.view "$shard" --clip 0 --out "$out/synthetic_clip0.rrd"
python3 -m loaders.preview --data "$out" --mixture synthetic --batches 2 --seed 0 --out "$out/preview"
python3 -m loaders.preview --data "$out" --mixture synthetic --batches 1 --seed 1 --sensors automotive --dropout off \
  --out "$out/preview_sensors"
python3 scripts/demo_forward.py "$out"/preview/batch_*.npz
python3 -m train.launch --preset smoke --data "$out" --out "$out/train" --nproc-per-node 2 progress=false
python3 -m train.plot "$out/train"
ckpt=$(ls -d "$out"/train/checkpoints/step_* | tail -n 1)
python3 scripts/demo_forward.py --weights "$ckpt/model.safetensors" "$out"/preview/batch_*.npz
echo "demo done: shards in $out/synthetic, sheet $out/synthetic_sheet.png, cloud $out/synthetic_cloud.glb,"
echo "           4D recording $out/synthetic_clip0.rrd (rerun $out/synthetic_clip0.rrd), batches in $out/preview"
echo "           (simulated automotive sensors next to the exact inputs, dropout off: $out/preview_sensors),"
echo "           training run in $out/train (metrics.jsonl, loss.png, checkpoints/)"
