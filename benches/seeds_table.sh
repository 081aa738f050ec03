#!/usr/bin/env bash
# docs/benchmarks.md's "Seeds" table: the default (K = 4, rigid bones, no method option) on each
# input for --seed 0 to 4, E_RMS_r = 2000·rms/diag of each written file's report
# (../shared/tools/seeds.sh), one markdown row per input: the five, their median and the worst.
# The exact-LBS rigs are generated here by ../shared/tools/make_lbs_anim.py.
#
#   benches/seeds_table.sh            (about five minutes on 2 cores)
#
# Needs a release build (cargo build --release -p skinfit-cli) and ../shared (data, tools);
# SKINFIT_BIN picks another binary, PY a Python with numpy (default the peers' venv), EXTRA
# adds options to every run (EXTRA="--splits 4").
set -euo pipefail
cd "$(dirname "$0")/.."
T=../shared/tools
D=../shared/data
PY=${PY:-$HOME/.cache/skinfit-peers/venv/bin/python}
export SKINFIT_BIN=${SKINFIT_BIN:-$PWD/target/release/skinfit}
EXTRA=${EXTRA:-}
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# NAME|B|INPUT AND READ FLAGS
rows=(
  "horse-gallop|20|$D/meshseq/horse-gallop.pc2 --mesh $D/meshseq/horse-gallop.obj"
  "horse-collapse|10|$D/meshseq/horse-collapse.pc2 --mesh $D/meshseq/horse-collapse.obj"
  "horse-collapse|20|$D/meshseq/horse-collapse.pc2 --mesh $D/meshseq/horse-collapse.obj"
  "dembones-bone (754 × 400)|10|$D/meshseq/dembones-bone.pc2 --mesh $D/meshseq/dembones-bone.obj"
  "tree5k (exact LBS)|20|$D/synthetic/tree5k.pc2 --mesh $D/synthetic/tree5k.obj"
)
# NAME|B|make_lbs_anim.py flags
rigs=(
  "exact LBS, tree, N 3000, P 80, seed 7|10|-N 3000 -P 80 -B 10 --topology tree --seed 7"
  "exact LBS, tree, N 6000, P 100, seed 8|30|-N 6000 -P 100 -B 30 --topology tree --seed 8"
  "exact LBS, chain, N 4000, P 60, seed 9|15|-N 4000 -P 60 -B 15 --topology chain --seed 9"
)
for i in "${!rigs[@]}"; do
  IFS='|' read -r name b flags <<<"${rigs[$i]}"
  # shellcheck disable=SC2086
  "$PY" "$T/make_lbs_anim.py" --out "$work/rig$i" -K 4 $flags >/dev/null
  rows+=("$name|$b|$work/rig$i.pc2 --mesh $work/rig$i.obj")
done
for m in Horse Fox Flamingo Parrot Stork; do rows+=("$m|16|$D/gltf/$m/$m.glb"); done
rows+=("CesiumMan|16|$D/gltf/CesiumMan/CesiumMan.glb")
echo "| input | B | default, seeds 0–4 | median | worst |"
echo "|---|---|---|---|---|"
for row in "${rows[@]}"; do
  IFS='|' read -r name b input <<<"$row"
  read -r file flags <<<"$input"
  # shellcheck disable=SC2086
  out=$(bash "$T/seeds.sh" "$file" "$b" "0 1 2 3 4" $flags -j 2 $EXTRA)
  five=$(awk '/^seed/ {printf "%s%s", sep, $4; sep=" "}' <<<"$out")
  read -r median worst < <(awk '/^min/ {print $4, $6}' <<<"$out")
  printf '| %s | %s | %s | **%.3f** | %.3f |\n' "$name" "$b" "$five" "$median" "$worst"
done
