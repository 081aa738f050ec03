"""docs/blender.md's screenshots: Blender's UI under Xvfb, the add-on's sidebar panel on horse-gallop
(rest OBJ + Mesh Cache modifier), then the converted armature. Run by blender/screenshots.sh in
two steps: in the background, build the two scenes (before and after the conversion) as .blend
files; then, for each, open it in Blender's UI under Xvfb and take a screenshot of the 3D view.

    blender -b --factory-startup --python blender/screenshots.py -- build --obj O --pc2 P \
        --binary skinfit --zip skinfit_blender.zip --dir WORK
    xvfb-run blender WORK/panel.blend --python blender/screenshots.py -- shoot --zip Z --png OUT.png
"""

import argparse
import math
import os
import sys

import bpy
from mathutils import Euler

argv = sys.argv[sys.argv.index("--") + 1 :]
parser = argparse.ArgumentParser()
parser.add_argument("mode", choices=("build", "shoot"))
for name in ("--obj", "--pc2", "--binary", "--dir", "--png"):
    parser.add_argument(name)
parser.add_argument("--zip", required=True)
parser.add_argument("--bones", type=int, default=20)
parser.add_argument("--running", action="store_true", help="shoot the whole window while a conversion runs")
A = parser.parse_args(argv)


def enable():
    bpy.ops.preferences.addon_install(filepath=A.zip, overwrite=True)
    bpy.ops.preferences.addon_enable(module="skinfit_blender")
    if A.binary:
        bpy.context.preferences.addons["skinfit_blender"].preferences.binary = A.binary


def build():
    enable()
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)
    if hasattr(bpy.ops.wm, "obj_import"):
        bpy.ops.wm.obj_import(filepath=A.obj, forward_axis="Y", up_axis="Z")
    else:
        bpy.ops.import_scene.obj(filepath=A.obj, axis_forward="Y", axis_up="Z", split_mode="OFF")
    obj = bpy.context.selected_objects[0]
    obj.name = "horse"
    obj.rotation_euler = (math.pi / 2, 0.0, 0.0)  # the data is y-up
    bpy.context.view_layer.objects.active = obj
    mod = obj.modifiers.new("cache", "MESH_CACHE")
    mod.cache_format = "PC2"
    mod.filepath = A.pc2
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 0, 47
    scene.frame_set(20)
    scene.skinfit.bones = A.bones
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(A.dir, "panel.blend"))
    bpy.ops.object.skinfit_convert("EXEC_DEFAULT", bones=A.bones)
    arm = bpy.data.objects["horse_rig"]
    arm.data.display_type = "OCTAHEDRAL"
    arm.select_set(True)
    scene.frame_set(20)
    bpy.ops.wm.save_as_mainfile(filepath=os.path.join(A.dir, "converted.blend"))


def view3d():
    for window in bpy.context.window_manager.windows:
        for area in window.screen.areas:
            if area.type == "VIEW_3D":
                region = next(r for r in area.regions if r.type == "WINDOW")
                return window, area, region
    raise RuntimeError("no 3D view")


def prepare_view():
    window, area, region = view3d()
    space = area.spaces.active
    space.show_region_ui = True
    space.overlay.show_floor = True
    space.shading.type = "SOLID"
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.screen.screen_full_area()
    window, area, region = view3d()
    for r in area.regions:
        if r.type == "UI" and hasattr(r, "active_panel_category"):
            r.active_panel_category = "skinfit"
    space = area.spaces.active
    space.region_3d.view_rotation = Euler((math.radians(72), 0.0, math.radians(35))).to_quaternion()
    with bpy.context.temp_override(window=window, area=area, region=region):
        bpy.ops.view3d.view_selected()


def click_sidebar_tab():
    """Blender 3.4 has no API to pick a sidebar tab: click it (blender --enable-event-simulate).
    The skinfit tab is the fourth, below Item, Tool and View."""
    window, area, region = view3d()
    ui = next(r for r in area.regions if r.type == "UI")
    x = ui.x + ui.width - 10
    y = area.y + area.height - 215
    for value in ("PRESS", "RELEASE"):
        window.event_simulate(type="LEFTMOUSE", value=value, x=x, y=y)


def shoot():
    enable()
    prepare_view()
    obj = bpy.context.active_object
    if obj is not None and obj.name.endswith("_skinned"):
        obj.select_set(False)  # stays active: the panel shows its figures
        bpy.data.objects["horse_rig"].select_set(True)

    def tab():
        if "active_panel_category" not in bpy.types.Region.bl_rna.properties:
            click_sidebar_tab()

    def run():
        # with Skeleton the re-fit runs long enough (about 12 s) to be seen running
        bpy.context.scene.skinfit.skeleton = True
        window, area, region = view3d()
        with bpy.context.temp_override(window=window, area=area, region=region):
            bpy.ops.object.skinfit_convert("INVOKE_DEFAULT")

    def shot():
        window, area, region = view3d()
        with bpy.context.temp_override(window=window, area=area, region=region):
            if A.running:
                bpy.ops.screen.screenshot(filepath=A.png)
            else:
                bpy.ops.screen.screenshot_area(filepath=A.png)
        print("wrote", A.png, flush=True)
        if A.running:  # Esc: the add-on stops skinfit
            for value in ("PRESS", "RELEASE"):
                window.event_simulate(type="ESC", value=value)

    def quit():
        bpy.ops.wm.quit_blender()

    bpy.app.timers.register(tab, first_interval=1.0)
    if A.running:
        bpy.app.timers.register(run, first_interval=2.0)
    bpy.app.timers.register(shot, first_interval=8.0 if A.running else 3.0)
    bpy.app.timers.register(quit, first_interval=10.0 if A.running else 4.0)


if A.mode == "build":
    build()
else:
    bpy.app.timers.register(lambda: shoot() and None, first_interval=1.0)
