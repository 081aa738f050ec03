#!/usr/bin/env bash
# How `skinfit compress` scales: wall time and peak memory as N·P grows (synthetic exact LBS
# animations, K = 4, B = 20 up to 10⁷ vertex-frames and B = 40 at 10⁸), then the BrainStem case (34,159 vertices × 1,309 frames).
# Writes the sections "scaling" and "brainstem" of docs/benchmarks.md.
#
# usage: benches/scaling.sh
# env:   SIZES      "N×P[×B] ..." (default "2000×50 5000×100 10000×200 20000×500 50000×2000×40";
#                   B defaults to 20)
#        PY         a Python with numpy (default ~/.cache/skinfit-peers/venv/bin/python, else
#                   benches/peers/.venv/bin/python from compare.sh)
#        TOOLS      the folder of make_lbs_anim.py (default ../shared/tools)
#        SKINFIT_DATA  the data folder (default ../shared/data); BrainStem is skipped without it
#        CACHE      where generated inputs are kept (default /tmp/skinfit-scaling)
#        THREADS    (default 2);  BRAINSTEM=0 skips BrainStem
#        WORK       keep the runs in this folder (default: a temporary one); the tables list
#                   every run in it, so sizes measured in separate invocations share one table
#        METHOD     skinfit's --method (default: none, skinfit's default method)
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/.." && pwd)
tools=${TOOLS:-$root/../shared/tools}
data=${SKINFIT_DATA:-$root/../shared/data}
cache=${CACHE:-/tmp/skinfit-scaling}
threads=${THREADS:-2}
method=${METHOD:-}
export METHOD=$method
method_args=()
[ -z "$method" ] || method_args=(--method "$method")
sizes=${SIZES:-"2000×50 5000×100 10000×200 20000×500 50000×2000×40"}
py=${PY:-$HOME/.cache/skinfit-peers/venv/bin/python}
[ -x "$py" ] || py=$here/peers/.venv/bin/python
doc=$root/docs/benchmarks.md
skinfit=$root/target/release/skinfit
if [ ! -x /usr/bin/time ]; then
  echo "/usr/bin/time is missing (GNU time measures the peak memory): apt-get install time" >&2
  exit 2
fi
if [ ! -f "$tools/make_lbs_anim.py" ]; then
  echo "skip: $tools/make_lbs_anim.py is absent, cannot generate the inputs"
  exit 0
fi
(cd "$root" && cargo build --release -q -p skinfit-cli)
mkdir -p "$cache" "$root/docs"
if [ -n "${WORK:-}" ]; then work=$WORK && mkdir -p "$work"; else
  work=$(mktemp -d) && trap 'rm -rf "$work"' EXIT; fi

# run NAME ARGS...: `skinfit compress ARGS`, timed, into $work/NAME.{time,report.json,run.json}
run() {
  local name=$1
  shift
  local t0 t1 rss
  t0=$(date +%s.%N)
  /usr/bin/time -v -o "$work/$name.time" "$skinfit" compress "$@" ${method_args[@]+"${method_args[@]}"} -j "$threads" \
    --report "$work/$name.report.json" -f -q || true
  t1=$(date +%s.%N)
  rss=$(sed -n 's/.*Maximum resident set size (kbytes): //p' "$work/$name.time")
  cpu=$(awk -F': ' '/(User|System) time \(seconds\)/ { s += $2 } END { print s + 0 }' "$work/$name.time")
  echo "{\"wall_seconds\": $(awk "BEGIN { print $t1 - $t0 }"), \"cpu_seconds\": $cpu, \"max_rss_kib\": ${rss:-0}}" \
    >"$work/$name.run.json"
}

for size in $sizes; do
  IFS='×' read -r n p b <<<"$size"
  b=${b:-20}
  name=lbs-$n-$p-$b
  prefix=$cache/$name
  # make_lbs_anim.py's animation, written a frame at a time (the same bytes; see the script)
  [ -f "$prefix.pc2" ] ||
    "$py" "$here/lbs_anim_stream.py" "$tools" --out "$prefix" -N "$n" -P "$p" -B "$b" -K 4 >/dev/null
  echo "== N≈$n × P=$p, B=$b"
  run "$name" "$prefix.pc2" "$work/$name.glb" --mesh "$prefix.obj" --bones "$b" --max-influences 4
  rm -f "$work/$name.glb"
done

brainstem=$data/gltf/BrainStem/BrainStem.glb
if [ "${BRAINSTEM:-1}" != 0 ] && [ -f "$brainstem" ]; then
  echo "== BrainStem"
  # -v names each phase on stderr; monitor.py stamps it with the time and memory of the moment
  python3 "$here/monitor.py" "$work/brainstem.log" "$work/brainstem.run.json" -- \
    "$skinfit" compress "$brainstem" "$work/brainstem.glb" --bones 18 --max-influences 4 ${method_args[@]+"${method_args[@]}"} \
    -j "$threads" --report "$work/brainstem.report.json" -f -v || true
  rm -f "$work/brainstem.glb"
elif [ "${BRAINSTEM:-1}" != 0 ]; then
  echo "skip BrainStem: $brainstem is absent"
fi

# every synthetic run in the work folder, smallest N·P first
mapfile -t names < <(cd "$work" && ls lbs-*.report.json 2>/dev/null | sed 's/\.report\.json$//' |
  awk -F- '{ print $2 * $3, $0 }' | sort -n | cut -d' ' -f2)
python3 "$here/scaling_table.py" "$doc" "$work" "$threads" ${names[@]+"${names[@]}"}
sed -n '/<!-- BEGIN scaling -->/,/<!-- END brainstem -->/p' "$doc"
