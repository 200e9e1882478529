#!/usr/bin/env bash
# Every task's generated motion (the shipped default model, CLI defaults) written as BVH and GLB,
# read back by Debian's Blender headless (tests/blender/joint_positions.py), and compared joint by
# joint with the motion the CLI shows (the .npy it writes next to them): the figures issue 16 asks
# per task. Usage: bash scripts/blender-per-task.sh [OUT_DIR]   (needs blender and python3-numpy)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-.cache/blender-per-task}
BIN=${BIN:-target/release/motionlab}
mkdir -p "$OUT"
SRC=${MOTIONLAB_SHARED:-../shared}/data/bandai-namco/dataset-1/data
WALK="$SRC/dataset-1_walk_normal_001.bvh"
STYLE="$SRC/dataset-1_walk_happy_001.bvh"
python3 - "$OUT/path.json" <<'PY'
import json, sys
pts = [{"frame": f, "joint": "pelvis", "position": [0.3 * (f / 40.0) ** 2, 0.95, 1.1 * f / 20]} for f in range(0, 120, 4)]
json.dump({"points": pts}, open(sys.argv[1], "w"))
PY
gen() { local name=$1; shift; "$BIN" generate "$@" --seed 3 -o "$OUT/$name.npy" >/dev/null 2>&1
        "$BIN" convert "$OUT/$name.npy" -o "$OUT/$name.bvh" >/dev/null 2>&1; "$BIN" convert "$OUT/$name.npy" -o "$OUT/$name.glb" >/dev/null 2>&1; }
gen unconditional --task unconditional --frames 120
gen masked --task masked --source "$WALK" --range 40-80 --frames 120
gen text --task text --text "a person kicks with the right leg" --frames 120
gen trajectory --task trajectory --hint "$OUT/path.json" --frames 120
gen inbetween --task inbetween --source "$WALK" --keyframes 0,60,119 --frames 120
gen text-edit --task text-edit --source "$WALK" --text "a person walks backwards" --frames 120
gen trajectory-edit --task trajectory-edit --source "$WALK" --hint "$OUT/path.json" --frames 120
gen style --task style --style "$STYLE" --frames 120
gen style-transfer --task style-transfer --source "$WALK" --style "$STYLE" --frames 120
for f in "$OUT"/*.bvh "$OUT"/*.glb; do
  blender -b --factory-startup --python-exit-code 1 --python tests/blender/joint_positions.py -- "$f" "$f.json" >/dev/null 2>&1
done
/usr/bin/python3 - "$OUT" <<'PY'
import json, sys, glob, os
import numpy as np
names = ["pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle", "right_ankle",
         "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head", "left_shoulder",
         "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist"]
out = sys.argv[1]
print(f"{'task':<16} {'frames':>6} {'BVH in Blender, worst mm':>25} {'GLB in Blender, worst mm':>25}")
for npy in sorted(glob.glob(os.path.join(out, "*.npy"))):
    task = os.path.basename(npy)[:-4]
    shown = np.load(npy)
    row = []
    for ext, scale in (("bvh", 0.01), ("glb", 1.0)):
        b = json.load(open(os.path.join(out, f"{task}.{ext}.json")))["bones"]
        theirs = np.stack([np.array(b[n]) for n in names], axis=1) * scale
        n = min(len(theirs), len(shown))
        row.append((len(theirs), np.linalg.norm(theirs[:n] - shown[:n], axis=2).max() * 1e3))
    print(f"{task:<16} {len(shown):>6} {row[0][1]:>19.4f} ({row[0][0]}) {row[1][1]:>19.4f} ({row[1][0]})")
PY
