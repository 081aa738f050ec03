#!/usr/bin/env bash
# The random-start study of docs/methods.md: `--method linear` against `--method lbfgs` from the
# same `--init random-weights` start, across f_tol values, on Horse.glb and dembones-bone.
# Prints the markdown rows of the "random-start table" (ERMS, DisPer, MaxAvgDist of the written
# file, iterations, seconds, and whether the stopping test or the cap ended the run, as the
# report's `stopped` says).
#
# usage: benches/random_start.sh
# env:   SKINFIT_DATA  the data folder (default ../shared/data)
#        FTOLS         (default "1e-5 1e-7 1e-9");  CAP  L-BFGS iteration cap (default 20000)
#        BONES         (default 10);  THREADS (default 2);  OUT  (default /tmp/skinfit-random-start)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
data=${SKINFIT_DATA:-$root/../shared/data}
ftols=${FTOLS:-"1e-5 1e-7 1e-9"}
cap=${CAP:-20000}
bones=${BONES:-10}
threads=${THREADS:-2}
out=${OUT:-/tmp/skinfit-random-start}
skinfit=$root/target/release/skinfit
(cd "$root" && cargo build --release --locked -p skinfit-cli -q)
mkdir -p "$out"

row() { # name method ftol json
  python3 - "$@" <<'EOF'
import json, sys
name, method, ftol, path = sys.argv[1:]
r = json.load(open(path))
e = r["error"]
by = [s["by"] for g in r["groups"] for s in g["stopped"]]
ended = "cap" if "iteration cap" in by else "test"
print(f"| {name} ({r['vertices']} × {r['frames']}) | {ftol} | {method} | {e['erms']:.4g} | "
      f"{e['disper']:.3f} | {e['max_avg_dist']:.4g} | {r['iterations']} ({ended}) | {r['seconds']:.1f} |")
EOF
}

echo "| input | f_tol | method | ERMS | DisPer % | MaxAvgDist | iterations (end) | seconds |"
echo "|---|---|---|---|---|---|---|---|"
for input in "$data/gltf/Horse/Horse.glb" "$data/meshseq/dembones-bone.glb"; do
  name=$(basename "$input" .glb)
  for f in $ftols; do
    common=(-f -q -b "$bones" -k 4 -j "$threads" --init random-weights --seed 0)
    "$skinfit" compress "$input" "$out/$name-linear-$f.glb" "${common[@]}" --method linear \
      --tolerance "$f" --iterations 100000 --report "$out/$name-linear-$f.json"
    row "$name" linear "$f" "$out/$name-linear-$f.json"
    "$skinfit" compress "$input" "$out/$name-lbfgs-$f.glb" "${common[@]}" --method lbfgs \
      --ftol "$f" --lbfgs-iterations "$cap" --report "$out/$name-lbfgs-$f.json"
    row "$name" lbfgs "$f" "$out/$name-lbfgs-$f.json"
  done
done
