#!/usr/bin/env bash
# End-to-end check with real glTF clients: every shipped sample is compressed by skinfit,
# validated by the Khronos glTF-Validator (0 errors, 0 warnings) and played in three.js; the
# error three.js shows (output against input, both played in three.js) must match the error
# skinfit reports within 1% (or within 1e-6 of the model's size for near-exact fits); with an
# error target (--max-error/--max-distance), the file as three.js plays it must meet it.
# usage: tests/e2e/check.sh [path/to/skinfit]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
skinfit=${1:-$root/target/release/skinfit}
(cd "$here" && [ -d node_modules/three ] || npm ci --no-audit --no-fund --silent)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# sample | options
cases=(
  "samples/dembones-bone.glb|--bones 10 --max-influences 4"
  "samples/RiggedSimple/RiggedSimple.glb|--bones 2 --max-influences 2"
  "samples/RiggedSimple/RiggedSimple.glb|--init given-bones --max-influences 4"
  "samples/AnimatedMorphCube/AnimatedMorphCube.gltf|--bones 6 --max-influences 4"
  "samples/dembones-bone.glb|--max-error 0.5%"
  "samples/dembones-bone.glb|--max-distance 3%"
  "samples/dembones-bone.glb|--bones 6 --skeleton --skeleton-iterations 30"
)
passed=0 failed=0
for c in "${cases[@]}"; do
  sample=${c%%|*} opts=${c#*|}
  name="$(basename "${sample%.*}")-$passed$failed"
  out="$work/$name.glb"
  ok=1
  "$skinfit" compress "$root/$sample" "$out" $opts --report "$work/$name.json" -q || ok=0
  if [ $ok = 1 ]; then
    node "$here/validate.mjs" "$out" || ok=0
    node "$here/play.mjs" "$root/$sample" "$work/$name.in.pc2" >/dev/null
    node "$here/play.mjs" "$out" "$work/$name.out.pc2" >/dev/null
    three=$(node "$here/compare.mjs" "$work/$name.in.pc2" "$work/$name.out.pc2")
    node -e '
      const r = JSON.parse(require("fs").readFileSync(process.argv[1], "utf8"));
      const t = JSON.parse(process.argv[2]);
      const a = r.error.erms, b = t.erms, floor = 1e-4 * r.error.diag; // ERMS is 100·rms
      const ok = Math.abs(a - b) <= 0.01 * Math.max(a, b) || Math.abs(a - b) <= floor;
      console.log(`  skinfit ERMS ${a.toPrecision(6)}, three.js ERMS ${b.toPrecision(6)}: ${ok ? "agree" : "DISAGREE"}`);
      const s = r.search;
      const met = !s || ((s.rms_bound === null || t.rms <= s.rms_bound) &&
        (s.max_distance_bound === null || t.max <= s.max_distance_bound));
      if (s) console.log(`  ${s.target}, ${r.bones} bones: three.js rms ${t.rms.toPrecision(6)}, max ${t.max.toPrecision(6)}: ${met ? "met" : "NOT MET"}`);
      process.exit(ok && met ? 0 : 1);' "$work/$name.json" "$three" || ok=0
  fi
  if [ $ok = 1 ]; then passed=$((passed + 1)); echo "e2e ok: $sample $opts"; else failed=$((failed + 1)); echo "e2e FAILED: $sample $opts"; fi
done
echo "e2e: $passed passed, $failed failed"
[ "$failed" = 0 ]
