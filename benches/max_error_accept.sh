#!/usr/bin/env bash
# The error-target search (--max-error / --max-distance) on real inputs, one row per target: the
# B found, the written file's error as three.js plays it against the bound, the error of a plain
# `--bones B−1` run (it must miss), whether the file is byte for byte the plain `--bones B` run's,
# the fits the search made, and the wall time of the search against the plain run (each the
# fastest of RUNS tries).
#
#   benches/max_error_accept.sh time [OUT_DIR]    the skinfit runs, timed (the part to hold
#                                                 flock -x /work/.cpu.lock for; about a minute)
#   benches/max_error_accept.sh check [OUT_DIR]   three.js playback of the files, then the table
#
# Needs a release build (cargo build --release -p skinfit-cli) and ../shared (data, tools).
# EXTRA adds options to every run (EXTRA="--method both"); BIN picks another binary.
set -euo pipefail
cd "$(dirname "$0")/.."
MODE=${1:?time or check}
OUT=${2:-/tmp/max_error_accept}
RUNS=${RUNS:-3}
EXTRA=${EXTRA:-}
T=../shared/tools
D=../shared/data
PY=${PY:-$HOME/.cache/skinfit-peers/venv/bin/python}
export NODE_PATH=${NODE_PATH:-$HOME/.cache/skinfit-peers/node/node_modules}
BIN=${BIN:-target/release/skinfit}
mkdir -p "$OUT"
H="$D/meshseq/horse-gallop.pc2 --mesh $D/meshseq/horse-gallop.obj"
# NAME|INPUT AND READ FLAGS|TARGET FLAGS|REFERENCE (what the input plays as)
rows=(
  "horse-0.2%|$H|--max-error 0.2%|$D/meshseq/horse-gallop.pc2"
  "horse-0.1%|$H|--max-error 0.1%|$D/meshseq/horse-gallop.pc2"
  "horse-0.05%|$H|--max-error 0.05%|$D/meshseq/horse-gallop.pc2"
  "horse-3mm|$H|--max-error 3mm|$D/meshseq/horse-gallop.pc2"
  "dembones-2%|$D/meshseq/dembones-bone.pc2 --mesh $D/meshseq/dembones-bone.obj|--max-distance 2%|$D/meshseq/dembones-bone.pc2"
  "cesium-1cm|$D/gltf/CesiumMan/CesiumMan.glb|--max-distance 1cm|$D/reference/CesiumMan.three.pc2"
)

# the fastest wall time of RUNS runs of "$@", in seconds
fastest() {
  local best=""
  for _ in $(seq "$RUNS"); do
    local t0 t1
    t0=$(date +%s.%N)
    "$@"
    t1=$(date +%s.%N)
    best=$(echo "$t0 $t1 $best" | awk '{ t = $2 - $1; if ($3 == "" || t < $3) print t; else print $3 }')
  done
  echo "$best"
}

if [ "$MODE" = check ]; then
  echo "| input | target | B | written file (three.js) | \`--bones B−1\` | = \`--bones B\` | fits | search / plain \`--bones B\` |"
  echo "|---|---|---|---|---|---|---|---|"
fi
for row in "${rows[@]}"; do
  IFS='|' read -r name input target ref <<< "$row"
  # shellcheck disable=SC2086
  case $MODE in
  time)
    code=0
    ts=$(fastest "$BIN" compress $input "$OUT/$name.glb" $target $EXTRA -f -q --report "$OUT/$name.json") || code=$?
    bones=$($PY -c "import json,sys; print(json.load(open(sys.argv[1]))['bones'])" "$OUT/$name.json")
    tp=$(fastest "$BIN" compress $input "$OUT/$name.plain.glb" --bones "$bones" $EXTRA -f -q)
    "$BIN" compress $input "$OUT/$name.fewer.glb" --bones $((bones - 1)) $EXTRA -f -q
    same=no
    cmp -s "$OUT/$name.glb" "$OUT/$name.plain.glb" && same=yes
    echo "$bones $ts $tp $same $code" > "$OUT/$name.time"
    ;;
  check)
    read -r bones ts tp same code < "$OUT/$name.time"
    for f in "$name" "$name.fewer"; do
      node $T/three_eval.mjs "$OUT/$f.glb" "$OUT/$f.pc2" > /dev/null
      $PY $T/compare_pc2.py "$ref" "$OUT/$f.pc2" > "$OUT/$f.cmp.json"
    done
    $PY - "$OUT" "$name" "$target" "$bones" "$ts" "$tp" "$same" <<'PY'
import json, sys
out, name, target, bones, ts, tp, same = sys.argv[1:]
rep = json.load(open(f"{out}/{name}.json"))
s = rep["search"]
key, bound = ("rmse_coord", s["rms_bound"]) if s["rms_bound"] is not None else ("max_dist", s["max_distance_bound"])
got = json.load(open(f"{out}/{name}.cmp.json"))[key]
fewer = json.load(open(f"{out}/{name}.fewer.cmp.json"))[key]
curve = s["skeletons"][0]["curve"]
kinds = {}
for c in curve:
    kinds[c["fit"]] = kinds.get(c["fit"], 0) + 1
what = "rms" if key == "rmse_coord" else "max"
print(f"| {name.split('-')[0]} | `{target}` | {bones} | {what} {got:.4e} ≤ {bound:.4e}: {'meets' if got <= bound else 'MISSES'} "
      f"| {fewer:.4e}: {'misses' if fewer > bound else 'MEETS'} | {same} "
      f"| {len(curve)} ({', '.join(f'{v} {k}' for k, v in kinds.items())}) "
      f"| {float(ts):.2f} / {float(tp):.2f} s ({float(ts) / float(tp):.1f}×) |")
PY
    ;;
  *) echo "usage: $0 time|check [OUT_DIR]" >&2; exit 2 ;;
  esac
done
