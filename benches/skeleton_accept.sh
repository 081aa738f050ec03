#!/usr/bin/env bash
# --skeleton against the free fit on real inputs: one row per input with the three.js error of
# both written files (E_RMS_r = 1000·RMS/(½·diag), diag = the input's frame-0 bounding box),
# their ratio, the validator's errors/warnings, the rig's roots and translation tracks, and how
# far its farthest joint lies from the mesh (the distance from a rest joint, inv(IBM)'s
# translation, to the nearest rest vertex of the skinned primitive, in % of its diagonal) and
# how many rest joints lie outside the mesh's bounding box (surely outside the body).
#
#   benches/skeleton_accept.sh [OUT_DIR]      (needs ../shared/tools set up, a release build)
#   FLAGS="--method both" benches/skeleton_accept.sh ...   (extra compress flags for both runs)
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${1:-/tmp/skeleton_accept}
T=../shared/tools
D=../shared/data
PY=${PY:-$HOME/.cache/skinfit-peers/venv/bin/python}
BIN=${BIN:-target/release/skinfit}
mkdir -p "$OUT"
# NAME INPUT BONES [extra flags]
inputs=(
  "horse-gallop $D/meshseq/horse-gallop.glb 20"
  "dembones-bone $D/meshseq/dembones-bone.glb 10"
  "horse-collapse $D/meshseq/horse-collapse.glb 20"
  "CesiumMan $D/gltf/CesiumMan/CesiumMan.glb 19"
)
echo "| input | B | E_RMS_r free (three.js) | E_RMS_r skeleton (three.js) | ratio | validator errors/warnings | roots | translation tracks | farthest joint from the mesh (% diag) | joints outside the bounding box | time free / skeleton (s) |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for row in "${inputs[@]}"; do
  set -- $row
  name=$1 input=$2 bones=$3
  # the reference: what a viewer shows of the input itself
  node $T/three_eval.mjs "$input" "$OUT/$name.ref.pc2" > /dev/null
  for mode in free skeleton; do
    flag=(); [ $mode = skeleton ] && flag=(--skeleton)
    "$BIN" compress "$input" "$OUT/$name.$mode.glb" --bones "$bones" ${FLAGS:-} "${flag[@]}" -f -q \
      --report "$OUT/$name.$mode.json"
    node $T/three_eval.mjs "$OUT/$name.$mode.glb" "$OUT/$name.$mode.pc2" > /dev/null
    $PY $T/compare_pc2.py "$OUT/$name.ref.pc2" "$OUT/$name.$mode.pc2" > "$OUT/$name.$mode.cmp.json"
  done
  node $T/validate.mjs "$OUT/$name.skeleton.glb" > "$OUT/$name.skeleton.validate.json" || true
  $PY - "$OUT" "$name" "$bones" <<'PY'
import json, struct, sys
import numpy as np
out, name, bones = sys.argv[1:]
def erms_r(mode):
    c = json.load(open(f"{out}/{name}.{mode}.cmp.json"))
    return 2 * c["ERMS_diag"]
v = json.load(open(f"{out}/{name}.skeleton.validate.json"))
rep = {m: json.load(open(f"{out}/{name}.{m}.json")) for m in ("free", "skeleton")}
with open(f"{out}/{name}.skeleton.glb", "rb") as fh:
    b = fh.read()
n = struct.unpack("<I", b[12:16])[0]
doc = json.loads(b[20:20 + n])
def floats(index, width):
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    at = 20 + n + 8 + view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    return np.frombuffer(b[at:at + 4 * width * acc["count"]], "<f4").reshape(-1, width).astype(float)
skinned = next(nd for nd in doc["nodes"] if "skin" in nd and "mesh" in nd)
rest = floats(doc["meshes"][skinned["mesh"]]["primitives"][0]["attributes"]["POSITION"], 3)
ibm = floats(doc["skins"][skinned["skin"]]["inverseBindMatrices"], 16).reshape(-1, 4, 4).transpose(0, 2, 1)
heads = np.array([np.linalg.inv(m)[:3, 3] for m in ibm])
gap = np.sqrt(((heads[:, None] - rest[None]) ** 2).sum(-1)).min(1).max()
far = 100 * gap / np.linalg.norm(rest.max(0) - rest.min(0))
outside = int((~((heads >= rest.min(0)) & (heads <= rest.max(0))).all(1)).sum())
moving = {c["target"]["node"] for a in doc.get("animations", []) for c in a["channels"] if c["target"]["path"] == "translation"}
joints = [j for s in doc.get("skins", []) for j in s["joints"]]
roots = sum(p is None for g in rep["skeleton"]["groups"] for p in g["skeleton"]["parents"])
f, s = erms_r("free"), erms_r("skeleton")
print(f"| {name} | {bones} | {f:.3f} | {s:.3f} | {s / f:.3f} | {v['numErrors']}/{v['numWarnings']} | {roots} | "
      f"{sum(j in moving for j in joints)} of {len(joints)} | {far:.1f} | {outside} of {len(heads)} | {rep['free']['seconds']:.1f} / {rep['skeleton']['seconds']:.1f} |")
PY
done
