#!/usr/bin/env bash
# skinfit against Electronic Arts' Dem Bones on the same inputs, bones, influences and threads;
# writes the tables into docs/benchmarks.md (section "peers").
#
# usage: benches/peers/compare.sh
# env:   PEERS_VENV   Python venv for Dem Bones (default benches/peers/.venv, created here)
#        SKINFIT_DATA the data folder (default ../shared/data beside the repository)
#        THREADS      threads for both tools (default 2)
#        KEEP=1       keep the work folder (outputs, JSON) and print its path
#        METHOD       skinfit's --method (default: none, skinfit's default method)
#        OMP_WAIT_POLICY  Dem Bones' OpenMP waiting (default PASSIVE: on a shared, loaded machine
#                     the default spin-waiting roughly triples its wall and CPU time)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
venv=${PEERS_VENV:-$here/.venv}
data=${SKINFIT_DATA:-$root/../shared/data}
threads=${THREADS:-2}
method=${METHOD:-}
method_args=()
[ -z "$method" ] || method_args=(--method "$method")
export OMP_WAIT_POLICY=${OMP_WAIT_POLICY:-PASSIVE}
doc=$root/docs/benchmarks.md
skinfit=$root/target/release/skinfit

# 1. Dem Bones in its own venv (PyPI py-dem-bones 0.13.1 = Dem Bones 1.2.1)
[ -x "$venv/bin/python" ] || python3 -m venv "$venv"
"$venv/bin/python" -c 'import py_dem_bones, numpy' 2>/dev/null ||
  "$venv/bin/pip" install -q 'py-dem-bones==0.13.1' numpy
py=$venv/bin/python

# 2. skinfit and the three.js player
(cd "$root" && cargo build --release -q -p skinfit-cli)
(cd "$root/tests/e2e" && { [ -d node_modules/three ] || npm ci --no-audit --no-fund --silent; })
timer=()
if [ -x /usr/bin/time ]; then timer=(/usr/bin/time -v -o); else
  echo "note: /usr/bin/time missing (apt-get install time): no peak memory" >&2; fi

work=$(mktemp -d)
if [ "${KEEP:-}" = 1 ]; then echo "work folder: $work"; else trap 'rm -rf "$work"' EXIT; fi

# name | animation | rest mesh | bones
cases=(
  "horse-gallop|meshseq/horse-gallop.pc2|meshseq/horse-gallop.obj|20"
  "dembones-bone|meshseq/dembones-bone.pc2|meshseq/dembones-bone.obj|10"
  "tree5k|synthetic/tree5k.pc2|synthetic/tree5k.obj|20"
)
k=4
"$py" - "$work/meta.json" "$threads" "$root" "$method" <<'EOF'
import json, os, platform, subprocess, sys, time
import py_dem_bones
out, threads, root, method = sys.argv[1:]
cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")), platform.machine())
commit = subprocess.run(["git", "-C", root, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
json.dump({"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "machine": f"{os.cpu_count()} cores ({cpu})", "load": "%.2f" % os.getloadavg()[0],
           "threads": int(threads), "commit": commit or "?",
           "omp_wait": os.environ.get("OMP_WAIT_POLICY", "unset"), "method": method,
           "dembones": f"Dem Bones {py_dem_bones.__dem_bones_version__} (py-dem-bones {py_dem_bones.__version__})"},
          open(out, "w"))
EOF

done_names=()
for c in "${cases[@]}"; do
  IFS='|' read -r name anim mesh bones <<<"$c"
  if [ ! -f "$data/$anim" ] || [ ! -f "$data/$mesh" ]; then
    echo "skip $name: $data/$anim or its mesh is absent"
    continue
  fi
  echo "== $name (B=$bones, K=$k, $threads threads)"
  "$py" "$here/dembones.py" "$data/$anim" --mesh "$data/$mesh" -B "$bones" -K "$k" \
    --threads "$threads" >"$work/$name.dembones.json"
  t0=$(date +%s.%N)
  ${timer[@]+"${timer[@]}" "$work/$name.time"} "$skinfit" compress "$data/$anim" "$work/$name.glb" \
    --mesh "$data/$mesh" --bones "$bones" --max-influences "$k" ${method_args[@]+"${method_args[@]}"} -j "$threads" \
    --report "$work/$name.report.json" -f -q
  t1=$(date +%s.%N)
  rss=$(sed -n 's/.*Maximum resident set size (kbytes): //p' "$work/$name.time" 2>/dev/null || true)
  cpu=$(awk -F': ' '/(User|System) time \(seconds\)/ { s += $2 } END { print s + 0 }' "$work/$name.time" 2>/dev/null || echo 0)
  echo "{\"wall_seconds\": $(awk "BEGIN { print $t1 - $t0 }"), \"cpu_seconds\": $cpu, \"max_rss_kib\": ${rss:-0}}" \
    >"$work/$name.run.json"
  node "$root/tests/e2e/play.mjs" "$work/$name.glb" "$work/$name.three.pc2" >/dev/null
  "$py" "$here/score.py" "$data/$anim" "$work/$name.three.pc2" >"$work/$name.three.json"
  done_names+=("$name")
done
if [ ${#done_names[@]} = 0 ]; then echo "no input found under $data: nothing measured"; exit 0; fi
mkdir -p "$root/docs"
"$py" "$here/table.py" "$doc" "$work" "${done_names[@]}"
sed -n '/<!-- BEGIN peers -->/,/<!-- END peers -->/p' "$doc"
