#!/usr/bin/env bash
# "Smallest file": bytes and error of `skinfit compress` → `gltfpack -cc` against `gltfpack -cc`
# alone on the morph-target input. Both final files are played by three.js (three_eval.mjs,
# with its MeshoptDecoder) at the input's keyframe times and compared with the input's own
# playback (vertices paired by their frame-0 position, as gltfpack reorders them):
# E_RMS_r = 2000·rms/diag, diag the input's rest bounding-box diagonal.
# usage: benches/smallest.sh [skinfit]   (needs ../shared/tools set up and tests/e2e's npm ci)
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
skinfit=${1:-$root/target/release/skinfit}
tools=$root/../shared/tools
data=$root/../shared/data
py=${PEERS_DIR:-$HOME/.cache/skinfit-peers}/venv/bin/python
gltfpack=$root/tests/e2e/node_modules/.bin/gltfpack
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# name | input | bones
cases=(
  "horse-gallop|$data/meshseq/horse-gallop.glb|20"
  "dembones-bone|$data/meshseq/dembones-bone.glb|10"
  "AnimatedMorphSphere|$data/gltf/AnimatedMorphSphere/AnimatedMorphSphere.gltf|8"
)
size() { stat -c %s "$1"; }
# the input's size: a .gltf with its .bin files
insize() { if [[ $1 == *.gltf ]]; then du -cb "$1" "$(dirname "$1")"/*.bin | tail -1 | cut -f1; else size "$1"; fi; }
gtf=$root/tests/e2e/node_modules/.bin/gltf-transform
# tool label | command (IN OUT appended)
packers=(
  "gltfpack -cc|pack_cc"
  "gltf-transform meshopt|pack_gtm"
)
pack_cc() { "$gltfpack" -cc -i "$1" -o "$2" >/dev/null 2>&1; }
pack_gtm() { "$gtf" meshopt "$1" "$2" >/dev/null 2>&1; }

echo "Measured $(date -u '+%Y-%m-%d %H:%M UTC') on $(nproc) cores, skinfit $(git -C "$root" rev-parse --short HEAD), gltfpack $("$gltfpack" -v 2>&1 | head -1 | tr -d '\n' | sed 's/^gltfpack //'), gltf-transform $("$gtf" --version 2>/dev/null | tail -1), three.js $(node -e 'console.log(require(process.argv[1]).version)' "$root/tests/e2e/node_modules/three/package.json"). Regenerate with \`benches/smallest.sh\`."
echo
echo "| input | B | input bytes | skinfit alone | E_RMS_r | tool | tool alone | E_RMS_r | skinfit → tool | E_RMS_r | smaller |"
echo "|---|---|---|---|---|---|---|---|---|---|---|"
for c in "${cases[@]}"; do
  IFS='|' read -r name input bones <<<"$c"
  "$skinfit" compress "$input" "$work/$name.sf.glb" --bones "$bones" --report "$work/$name.json" -q
  node "$tools/three_eval.mjs" "$input" "$work/$name.ref.pc2" --json-out "$work/$name.ref.json" >/dev/null
  times=$(node -e 'console.log(JSON.parse(require("fs").readFileSync(process.argv[1])).times.join(","))' "$work/$name.ref.json")
  diag=$(node -e 'console.log(JSON.parse(require("fs").readFileSync(process.argv[1])).error.diag)' "$work/$name.json")
  e() { # E_RMS_r of $work/$name.$1.glb as three.js plays it
    node "$tools/three_eval.mjs" "$work/$name.$1.glb" "$work/$name.$1.pc2" --times "$times" >/dev/null
    "$py" "$tools/compare_pc2.py" "$work/$name.ref.pc2" "$work/$name.$1.pc2" --match-frame0 |
      node -e 'let s="";process.stdin.on("data",d=>s+=d).on("end",()=>{const r=JSON.parse(s);console.log((2000*r.rmse_coord/process.argv[1]).toFixed(3))})' "$diag"
  }
  own=$(e sf) # skinfit's own file, as three.js plays it
  for p in "${packers[@]}"; do
    label=${p%%|*} cmd=${p#*|}
    $cmd "$input" "$work/$name.alone.glb"
    $cmd "$work/$name.sf.glb" "$work/$name.chain.glb"
    a=$(size "$work/$name.alone.glb") b=$(size "$work/$name.chain.glb")
    echo "| $name | $bones | $(insize "$input") | $(size "$work/$name.sf.glb") | $own | $label | $a | $(e alone) | $b | $(e chain) | $(node -e "console.log(($a/$b).toFixed(1)+'×')") |"
  done
done
