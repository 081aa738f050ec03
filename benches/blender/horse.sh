#!/usr/bin/env bash
# horse-gallop (../shared/data/meshseq) converted inside Blender (Mesh Cache modifier on the OBJ,
# then the add-on) and on the command line, same frames and options. Prints both ERMS and
# times. Usage: benches/blender/horse.sh [SKINFIT_BINARY] [BONES]; run under the exclusive
# CPU lock for timings.
set -euo pipefail
cd "$(dirname "$0")/../.."
binary=$(realpath "${1:-target/release/skinfit}")
bones=${2:-20}
data=../shared/data/meshseq
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 blender/build_zip.py "$work/skinfit_blender.zip" >/dev/null
echo "== Blender $(blender --version 2>/dev/null | head -1 | cut -d' ' -f2): Mesh Cache + Convert to Skinned (skinfit)"
BLENDER_USER_SCRIPTS="$work/scripts" BLENDER_USER_CONFIG="$work/config" \
    blender -b --factory-startup --python-exit-code 1 --python benches/blender/mesh_cache.py -- \
    --obj "$data/horse-gallop.obj" --pc2 "$data/horse-gallop.pc2" --binary "$binary" \
    --zip "$work/skinfit_blender.zip" --bones "$bones" | grep -E "^(RESULT|Mesh Cache|Info: skinfit)"
echo "== command line"
start=$(date +%s.%N)
"$binary" compress "$data/horse-gallop.pc2" "$work/cli.glb" --mesh "$data/horse-gallop.obj" \
    --bones "$bones" --report "$work/cli.json" -q
end=$(date +%s.%N)
python3 -c "import json,sys; r=json.load(open(sys.argv[1])); print('CLI erms %.6f erms_diag %.6f disper %.6f skinfit_seconds %.2f' % (r['error']['erms'], r['error']['erms_diag'], r['error']['disper'], r['seconds']))" "$work/cli.json"
echo "CLI wall_seconds $(python3 -c "print(round($end - $start, 2))")"
echo "load average: $(cut -d' ' -f1-3 /proc/loadavg)"
