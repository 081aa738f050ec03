"""The add-on as a user runs it, in Blender's UI under Xvfb, run by blender/tests/run.sh:

    xvfb-run blender --factory-startup --enable-event-simulate --python blender/tests/test_ui.py \
        -- --binary skinfit --zip skinfit_blender.zip

Object ▸ Animation ▸ Convert to Skinned (skinfit) opens its dialog, Return confirms it, skinfit
runs in the background while Blender goes on handling events (the checks here run from a timer
during the run), the result matches the original as in the headless test, and one undo step
takes it back. Then a run is
cancelled with Esc (a stand-in for skinfit that runs until stopped, since a real run may end
first): the process is stopped, nothing is added, no temporary files are left. Keep Armature
runs in the background too, and one undo step takes its bones off the armature again.
Blender exits with status 0 only when every check passed.
"""

import glob
import os
import sys
import tempfile
import time
import traceback

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from samples import clear_scene, erms, modifier_sample, rigged_shape_key_sample, world_positions

ADDON = "skinfit_blender"
ARGS = dict(zip(sys.argv[sys.argv.index("--") + 1 :: 2], sys.argv[sys.argv.index("--") + 2 :: 2]))


def check(condition, message):
    if not condition:
        raise AssertionError(message)
    print(f"ok: {message}", flush=True)


def within(started, limit, what):
    if time.monotonic() - started > limit:
        raise AssertionError(f"{what} took more than {limit} s")


def view3d():
    window = bpy.context.window_manager.windows[0]
    area = next(a for a in window.screen.areas if a.type == "VIEW_3D")
    region = next(r for r in area.regions if r.type == "WINDOW")
    return window, area, region


def press(window, key):
    for value in ("PRESS", "RELEASE"):
        window.event_simulate(type=key, value=value)


def children(argv0):
    """Processes started by this Blender whose argv[0] ends with `argv0`."""
    me = str(os.getpid())
    found = []
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            with open(stat) as f:
                fields = f.read().rsplit(")", 1)[1].split()
            with open(stat.replace("stat", "cmdline"), "rb") as f:
                first = f.read().split(b"\0")[0].decode(errors="replace")
        except OSError:
            continue
        if fields[1] == me and first.endswith(argv0):
            found.append(stat)
    return found


# stands in for skinfit in the Esc test: runs until it is stopped (a real run may end first)
FAKE_SKINFIT = """#!/bin/sh
echo "skinfit: reading $3" >&2
exec sleep 600
"""


def frames_of_scene():
    scene = bpy.context.scene
    return list(range(scene.frame_start, scene.frame_end + 1))


def our_temp_dirs():
    return set(glob.glob(os.path.join(tempfile.gettempdir(), "skinfit-blender-*")))


def scenario():
    """A generator stepped by a timer: each `yield` gives Blender's event loop a turn."""
    bpy.ops.preferences.addon_install(filepath=ARGS["--zip"], overwrite=True)
    bpy.ops.preferences.addon_enable(module=ADDON)
    bpy.context.preferences.addons[ADDON].preferences.binary = ARGS["--binary"]
    temps_before = our_temp_dirs()

    # 1. the menu's dialog, confirmed with Return; skinfit in the background
    clear_scene()
    obj = modifier_sample()
    frames = list(range(bpy.context.scene.frame_start, bpy.context.scene.frame_end + 1))
    before = world_positions(obj, frames)
    names = set(bpy.data.objects.keys())
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.ed.undo_push(message="before the conversion")
        result = bpy.ops.object.skinfit_convert(
            "INVOKE_DEFAULT", dialog=True, bones=8, method="both", lbfgs_iterations=3000
        )
    check(result == {"RUNNING_MODAL"}, f"the menu entry opens the dialog ({result})")
    yield
    press(window, "RET")
    started = time.monotonic()
    ticks, saw_child = 0, False
    while f"{obj.name}_rig" not in bpy.data.objects:
        within(started, 120, "the background run")
        saw_child = saw_child or bool(children("skinfit"))
        ticks += 1
        yield
    seconds = time.monotonic() - started
    print(f"background run: {seconds:.1f} s, {ticks} timer turns of Blender's event loop meanwhile")
    # a timer turn that saw skinfit alive: the event loop ran while skinfit did
    check(saw_child, "Blender kept handling events while skinfit ran")
    conv = bpy.data.objects[f"{obj.name}_skinned"]
    measured, reported = erms(before, world_positions(conv, frames)), conv["skinfit_erms"]
    print(f"{obj.name}: skinfit ERMS {reported:.6f}, Blender ERMS {measured:.6f}")
    check(
        abs(measured - reported) <= 0.01 * reported,
        "the converted object matches skinfit's figure within 1 %",
    )
    check(obj.hide_get(), "the original is hidden")
    name = obj.name
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.ed.undo()
    yield
    obj = bpy.data.objects[name]  # undo replaces the data-blocks
    check(
        set(bpy.data.objects.keys()) == names and not obj.hide_get(),
        "one undo step removes the rig and shows the original again",
    )

    # 1b. Keep Armature in the background: the new bones on the mesh's own armature, and one
    # undo step takes them off it again
    clear_scene()
    obj = rigged_shape_key_sample()
    arm = obj.modifiers["Armature"].object
    before = world_positions(obj, frames_of_scene())
    names, bones_before = set(bpy.data.objects.keys()), len(arm.data.bones)
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.ed.undo_push(message="before keeping the armature")
        result = bpy.ops.object.skinfit_convert("INVOKE_DEFAULT", keep_armature=True, bones=2)
    check(result == {"RUNNING_MODAL"}, f"Keep Armature runs in the background ({result})")
    started = time.monotonic()
    while f"{obj.name}_skinned" not in bpy.data.objects:
        within(started, 60, "the Keep Armature run")
        yield
    conv = bpy.data.objects[f"{obj.name}_skinned"]
    measured = erms(before, world_positions(conv, frames_of_scene()))
    check(len(arm.data.bones) == bones_before + 2, "Keep Armature added two bones to the armature")
    check(measured < 1e-3, f"the converted mesh plays the shape keys on the new bones (ERMS {measured:.3g})")
    name, arm_name = obj.name, arm.name
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.ed.undo()
    yield
    obj, arm = bpy.data.objects[name], bpy.data.objects[arm_name]
    check(
        set(bpy.data.objects.keys()) == names and not obj.hide_get() and len(arm.data.bones) == bones_before,
        "one undo step removes the new bones and the copy, and shows the original again",
    )

    # 2. Esc while skinfit runs: stopped, nothing added, nothing left behind
    fake_dir = tempfile.mkdtemp(prefix="fake-skinfit-")
    fake = os.path.join(fake_dir, "skinfit")
    with open(fake, "w") as f:
        f.write(FAKE_SKINFIT)
    os.chmod(fake, 0o755)
    bpy.context.preferences.addons[ADDON].preferences.binary = fake
    clear_scene()
    obj = modifier_sample()
    names = set(bpy.data.objects.keys())
    window, area, region = view3d()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.object.skinfit_convert("INVOKE_DEFAULT", bones=8)
    started = time.monotonic()
    while not children("sleep"):
        within(started, 30, "starting skinfit")
        yield
    for _ in range(5):
        yield
    press(window, "ESC")
    started = time.monotonic()
    while children("sleep"):
        within(started, 10, "stopping skinfit on Esc")
        yield
    print("ok: Esc stopped skinfit")
    for _ in range(3):
        yield
    check(set(bpy.data.objects.keys()) == names, "a cancelled run adds nothing")
    check(not obj.hide_get(), "a cancelled run leaves the original visible")
    check(our_temp_dirs() == temps_before, "no temporary files are left")
    os.remove(fake)
    os.rmdir(fake_dir)
    print("all UI checks passed", flush=True)


STEPS = None


def tick():
    global STEPS
    try:
        if STEPS is None:
            STEPS = scenario()
        next(STEPS)
        return 0.2
    except StopIteration:
        code = 0
    except Exception:
        traceback.print_exc()
        code = 1
    sys.stdout.flush()
    os._exit(code)


bpy.app.timers.register(tick, first_interval=1.0)
