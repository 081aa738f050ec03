#!/usr/bin/env bash
# The add-on's tests: builds the zip, installs it into a throw-away Blender user directory and
# runs blender/tests/test_addon.py (headless), then blender/tests/test_ui.py (the UI under Xvfb;
# skipped with a message when xvfb-run is missing). Usage: blender/tests/run.sh [SKINFIT_BINARY]
# With BPY_PYTHON set to a Python that has the `bpy` module (pip install bpy==4.5.*), the same
# test also runs there: the 4.x API.
set -euo pipefail
cd "$(dirname "$0")/../.."
binary=$(realpath "${1:-target/release/skinfit}")
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
python3 blender/build_zip.py "$work/skinfit_blender.zip" >/dev/null
export BLENDER_USER_SCRIPTS="$work/scripts" BLENDER_USER_CONFIG="$work/config"
blender -b --factory-startup --python-exit-code 1 \
    --python blender/tests/test_addon.py -- --binary "$binary" --zip "$work/skinfit_blender.zip"
if command -v xvfb-run >/dev/null; then
    xvfb-run -a -s "-screen 0 1280x800x24" blender --factory-startup --enable-event-simulate \
        --python blender/tests/test_ui.py -- --binary "$binary" --zip "$work/skinfit_blender.zip"
else
    echo "blender/tests/run.sh: xvfb-run not found (Debian package xvfb): UI test skipped" >&2
fi
if [ -n "${BPY_PYTHON:-}" ]; then
    rm -rf "$work/scripts" "$work/config"
    "$BPY_PYTHON" blender/tests/test_addon.py -- --binary "$binary" --zip "$work/skinfit_blender.zip"
fi
