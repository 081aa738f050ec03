#!/usr/bin/env bash
# --skeleton against the free fit on real inputs: one row per input with the three.js error of
# both written files (E_RMS_r = 1000·RMS/(½·diag), diag = the input's frame-0 bounding box),
# their ratio, the validator's errors/warnings, the rig's roots and translation tracks.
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
echo "| input | B | E_RMS_r free (three.js) | E_RMS_r skeleton (three.js) | ratio | validator errors/warnings | roots | translation tracks | time free / skeleton (s) |"
echo "|---|---|---|---|---|---|---|---|---|"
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
import json, sys
out, name, bones = sys.argv[1:]
def erms_r(mode):
    c = json.load(open(f"{out}/{name}.{mode}.cmp.json"))
    return 2 * c["ERMS_diag"]
v = json.load(open(f"{out}/{name}.skeleton.validate.json"))
rep = {m: json.load(open(f"{out}/{name}.{m}.json")) for m in ("free", "skeleton")}
doc_json = None
import struct
with open(f"{out}/{name}.skeleton.glb", "rb") as fh:
    b = fh.read()
n = struct.unpack("<I", b[12:16])[0]
doc = json.loads(b[20:20 + n])
moving = {c["target"]["node"] for a in doc.get("animations", []) for c in a["channels"] if c["target"]["path"] == "translation"}
joints = [j for s in doc.get("skins", []) for j in s["joints"]]
roots = sum(p is None for g in rep["skeleton"]["groups"] for p in g["skeleton"]["parents"])
f, s = erms_r("free"), erms_r("skeleton")
print(f"| {name} | {bones} | {f:.3f} | {s:.3f} | {s / f:.3f} | {v['numErrors']}/{v['numWarnings']} | {roots} | "
      f"{sum(j in moving for j in joints)} of {len(joints)} | {rep['free']['seconds']:.1f} / {rep['skeleton']['seconds']:.1f} |")
PY
done
