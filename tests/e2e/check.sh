#!/usr/bin/env bash
# End-to-end check with real glTF clients: every shipped sample is compressed by skinfit,
# validated by the Khronos glTF-Validator (0 errors, 0 warnings) and played in three.js; the
# error three.js shows (output against input, both played in three.js) must match the error
# skinfit reports within 1% (or within 1e-6 of the model's size for near-exact fits); with an
# error target (--max-error/--max-distance), the file as three.js plays it must meet it.
# Then the same samples as real-world tools compress them (gltfpack -c, -cc and -cf (meshopt
# optional, with fallback data), gltf-transform meshopt and draco, at the versions pinned in
# package-lock.json): `skinfit bake` of each such file must equal three.js's playback of it
# (with its MeshoptDecoder and DRACOLoader) within 1e-5 of the model's diagonal, and `skinfit
# compress` of it must pass the checks above and fit as well as the uncompressed sample. And
# `--keep-skeleton` on RobotExpressive with its expressions animated: validator-clean, and
# within 0.1 × the error of dropping the morphs as three.js plays it.
# usage: tests/e2e/check.sh [path/to/skinfit]
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
skinfit=${1:-$root/target/release/skinfit}
(cd "$here" && [ -d node_modules/gltfpack ] || npm ci --no-audit --no-fund --silent)
bin=$here/node_modules/.bin
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

# compress INPUT NAME OPTIONS...: skinfit compress, validate, play both in three.js, compare
compress() {
  local input=$1 name=$2 three
  shift 2
  local out="$work/$name.glb"
  "$skinfit" compress "$input" "$out" "$@" --report "$work/$name.json" -q || return 1
  node "$here/validate.mjs" "$out" || return 1
  node "$here/play.mjs" "$input" "$work/$name.in.pc2" >/dev/null || return 1
  node "$here/play.mjs" "$out" "$work/$name.out.pc2" >/dev/null || return 1
  three=$(node "$here/compare.mjs" "$work/$name.in.pc2" "$work/$name.out.pc2") || return 1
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
    process.exit(ok && met ? 0 : 1);' "$work/$name.json" "$three"
}

# bake INPUT NAME: skinfit bake against three.js's playback of the same file
bake() {
  local input=$1 name=$2 three
  "$skinfit" bake "$input" "$work/$name.bake.pc2" >/dev/null || return 1
  node "$here/play.mjs" "$input" "$work/$name.three.pc2" >/dev/null || return 1
  three=$(node "$here/compare.mjs" "$work/$name.three.pc2" "$work/$name.bake.pc2") || return 1
  node -e '
    const t = JSON.parse(process.argv[1]);
    const ok = t.max <= 1e-5 * t.diag;
    console.log(`  bake vs three.js: max ${t.max.toPrecision(3)} = ${(t.max / t.diag).toPrecision(3)} of the diagonal: ${ok ? "equal" : "DIFFERENT"}`);
    process.exit(ok ? 0 : 1);' "$three"
}

passed=0 failed=0
result() { # result OK LABEL
  if [ "$1" = 1 ]; then passed=$((passed + 1)); echo "e2e ok: $2"; else failed=$((failed + 1)); echo "e2e FAILED: $2"; fi
}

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
for c in "${cases[@]}"; do
  sample=${c%%|*} opts=${c#*|}
  name="$(basename "${sample%.*}")-$passed$failed"
  ok=1
  # shellcheck disable=SC2086
  compress "$root/$sample" "$name" $opts || ok=0
  result $ok "$sample $opts"
done

# --keep-skeleton on a real model: RobotExpressive with its face expressions animated
# (expressions.mjs), 6 joints added. Validator-clean, and as three.js plays it (meshes paired by
# their glTF index: the face and the hands move to root nodes) within 0.1 × the error of the
# sample itself, which is the input with its morphs dropped.
ok=1
robot="$work/robot-expressive.glb"
node "$here/expressions.mjs" "$root/samples/RobotExpressive/RobotExpressive.glb" "$robot" || ok=0
[ $ok = 1 ] && { "$skinfit" compress "$robot" "$work/robot-kept.glb" --keep-skeleton --bones 6 -q &&
  node "$here/validate.mjs" "$work/robot-kept.glb" &&
  node "$here/play.mjs" "$robot" "$work/robot.in.pc2" --by-mesh >/dev/null &&
  node "$here/play.mjs" "$work/robot-kept.glb" "$work/robot.kept.pc2" --by-mesh >/dev/null &&
  node "$here/play.mjs" "$root/samples/RobotExpressive/RobotExpressive.glb" "$work/robot.dropped.pc2" --by-mesh >/dev/null &&
  node -e '
    const [kept, dropped] = process.argv.slice(1).map((s) => JSON.parse(s).rms);
    const ok = kept <= 0.1 * dropped;
    console.log(`  three.js rms: kept skeleton ${kept.toPrecision(4)}, morphs dropped ${dropped.toPrecision(4)}: ratio ${(kept / dropped).toPrecision(3)} ${ok ? "<= 0.1" : "> 0.1"}`);
    process.exit(ok ? 0 : 1);' "$(node "$here/compare.mjs" "$work/robot.in.pc2" "$work/robot.kept.pc2")" \
    "$(node "$here/compare.mjs" "$work/robot.in.pc2" "$work/robot.dropped.pc2")" || ok=0; }
result $ok "samples/RobotExpressive with expressions: --keep-skeleton --bones 6"

# Real-world compressed input: sample | options, each through every tool below.
compressed=(
  "samples/dembones-bone.glb|--bones 10 --max-influences 4"
  "samples/RiggedSimple/RiggedSimple.glb|--bones 2 --max-influences 2"
  "samples/AnimatedMorphCube/AnimatedMorphCube.gltf|--bones 6 --max-influences 4"
)
# and a textured skinned model from ../shared/data (or $SKINFIT_DATA) when it is there
cesium=${SKINFIT_DATA:-$root/../shared/data}/gltf/CesiumMan/CesiumMan.glb
[ -f "$cesium" ] && compressed+=("$(realpath --relative-to="$root" "$cesium")|--bones 12 --max-influences 4")
tools=(
  "gltfpack -c|$bin/gltfpack -c -i"
  "gltfpack -cc|$bin/gltfpack -cc -i"
  "gltfpack -cf|$bin/gltfpack -cf -i"
  "gltf-transform meshopt|$bin/gltf-transform meshopt"
  "gltf-transform draco|$bin/gltf-transform draco"
)
for c in "${compressed[@]}"; do
  sample=${c%%|*} opts=${c#*|}
  plain="$(basename "${sample%.*}")-plain"
  # shellcheck disable=SC2086
  compress "$root/$sample" "$plain" $opts >/dev/null || { result 0 "$sample $opts"; continue; }
  for t in "${tools[@]}"; do
    label=${t%%|*} cmd=${t#*|}
    name="$(basename "${sample%.*}")-${label// /_}"
    packed="$work/$name.packed.glb"
    ok=1
    # shellcheck disable=SC2086
    if [[ $cmd == *gltfpack* ]]; then $cmd "$root/$sample" -o "$packed" >/dev/null 2>&1 || ok=0
    else $cmd "$root/$sample" "$packed" >/dev/null 2>&1 || ok=0; fi
    [ $ok = 1 ] && { bake "$packed" "$name" || ok=0; }
    # shellcheck disable=SC2086
    [ $ok = 1 ] && { compress "$packed" "$name" $opts || ok=0; }
    # and it fits as well as the uncompressed sample (E_RMS_diag within 1.5× + 1e-3)
    [ $ok = 1 ] && { node -e '
      const [a, b] = process.argv.slice(1).map((f) => JSON.parse(require("fs").readFileSync(f, "utf8")).error.erms_diag);
      const ok = a <= 1.5 * b + 1e-3;
      console.log(`  E_RMS_diag ${a.toPrecision(4)}, uncompressed input ${b.toPrecision(4)}: ${ok ? "as good" : "WORSE"}`);
      process.exit(ok ? 0 : 1);' "$work/$name.json" "$work/$plain.json" || ok=0; }
    result $ok "$sample through $label: bake, compress $opts"
  done
done
# A second, static instance of gltfpack's compressed mesh keeps that mesh, so its meshopt views
# stay compressed in skinfit's output (EXT_meshopt_compression still required, a fallback
# buffer without data): still validator-clean and played alike.
ok=1
"$bin/gltfpack" -c -i "$root/samples/dembones-bone.glb" -o "$work/static.packed.glb" >/dev/null 2>&1 || ok=0
[ $ok = 1 ] && node -e '
  const fs = require("fs"), [src, dst] = process.argv.slice(1), b = fs.readFileSync(src);
  const n = b.readUInt32LE(12), j = JSON.parse(b.subarray(20, 20 + n).toString());
  j.nodes.push({ mesh: 0, translation: [5, 0, 0], name: "static copy" });
  j.scenes[0].nodes.unshift(j.nodes.length - 1); // first: it stays first in the output
  let js = Buffer.from(JSON.stringify(j)); js = Buffer.concat([js, Buffer.alloc((4 - js.length % 4) % 4, 0x20)]);
  const rest = b.subarray(20 + n), head = Buffer.alloc(20);
  head.write("glTF", 0); head.writeUInt32LE(2, 4); head.writeUInt32LE(20 + js.length + rest.length, 8);
  head.writeUInt32LE(js.length, 12); head.writeUInt32LE(0x4e4f534a, 16);
  fs.writeFileSync(dst, Buffer.concat([head, js, rest]));' "$work/static.packed.glb" "$work/static-in.glb" || ok=0
# three.js plays both instances, skinfit's report covers the fitted one: the static half adds
# no error, so three.js's ERMS over both is the report's / √2.
[ $ok = 1 ] && { "$skinfit" compress "$work/static-in.glb" "$work/static.glb" --bones 10 --report "$work/static.json" -q &&
  node "$here/validate.mjs" "$work/static.glb" &&
  node "$here/play.mjs" "$work/static-in.glb" "$work/static.in.pc2" >/dev/null &&
  node "$here/play.mjs" "$work/static.glb" "$work/static.out.pc2" >/dev/null &&
  node -e '
  const fs = require("fs"), [out, report, three] = process.argv.slice(1);
  const b = fs.readFileSync(out), j = JSON.parse(b.subarray(20, 20 + b.readUInt32LE(12)).toString());
  const kept = (j.extensionsRequired ?? []).includes("EXT_meshopt_compression") && j.buffers.length === 2;
  const a = JSON.parse(fs.readFileSync(report, "utf8")).error.erms, t = JSON.parse(three).erms * Math.SQRT2;
  const agree = Math.abs(a - t) <= 0.01 * Math.max(a, t);
  console.log(`  static instance: EXT_meshopt_compression ${kept ? "kept" : "NOT KEPT"}; skinfit ERMS ${a.toPrecision(6)}, three.js ${t.toPrecision(6)}: ${agree ? "agree" : "DISAGREE"}`);
  process.exit(kept && agree ? 0 : 1);' "$work/static.glb" "$work/static.json" \
    "$(node "$here/compare.mjs" "$work/static.in.pc2" "$work/static.out.pc2")" || ok=0; }
result $ok "gltfpack -c dembones-bone with a static instance: compressed views kept"

echo "e2e: $passed passed, $failed failed"
[ "$failed" = 0 ]
