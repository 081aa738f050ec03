#!/usr/bin/env bash
# docs/blender.md's screenshots (docs/blender-panel.png, -running.png, -converted.png): Blender's UI
# under Xvfb on horse-gallop from ../shared/data/meshseq. Usage: blender/screenshots.sh [SKINFIT]
set -euo pipefail
cd "$(dirname "$0")/.."
binary=$(realpath "${1:-target/release/skinfit}")
data=$(realpath ../shared/data/meshseq)
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 blender/build_zip.py "$work/skinfit_blender.zip" >/dev/null
export BLENDER_USER_SCRIPTS="$work/scripts" BLENDER_USER_CONFIG="$work/config"
blender -b --factory-startup --python-exit-code 1 --python blender/screenshots.py -- build \
    --obj "$data/horse-gallop.obj" --pc2 "$data/horse-gallop.pc2" --binary "$binary" \
    --zip "$work/skinfit_blender.zip" --dir "$work" | grep -E "^(Info|Error)"
for scene in panel converted; do
    xvfb-run -a -s "-screen 0 1600x1000x24" blender --enable-event-simulate "$work/$scene.blend" \
        --python blender/screenshots.py -- shoot --zip "$work/skinfit_blender.zip" \
        --png "$PWD/docs/blender-$scene.png" | grep -E "^(wrote|Error)"
done
xvfb-run -a -s "-screen 0 1600x1000x24" blender --enable-event-simulate "$work/panel.blend" \
    --python blender/screenshots.py -- shoot --zip "$work/skinfit_blender.zip" --binary "$binary" \
    --running --png "$PWD/docs/blender-running.png" | grep -E "^(wrote|Error|Info)"
if command -v mogrify >/dev/null; then  # smaller files: 1200 px wide, 256 colours
    mogrify -resize '1200x>' -strip -colors 256 docs/blender-panel.png docs/blender-running.png docs/blender-converted.png
fi
