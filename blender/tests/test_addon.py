"""Headless test of the add-on, run by blender/tests/run.sh:

    blender -b --factory-startup --python-exit-code 1 --python blender/tests/test_addon.py -- \
        --binary target/release/skinfit --zip target/skinfit_blender.zip

Installs the zip, then on two animations built here — shape keys on a sphere, and a Simple
Deform modifier with a keyed angle on a moved, rotated tube — converts the mesh and checks that
the converted object's evaluated vertices over the frame range are the original's up to the
error skinfit reported (E_RMS of Blender's own evaluation within 1 % of skinfit's), and that the
rig is what the add-on promises. Then a bad binary path, a non-mesh object, a one-frame range and
an input skinfit itself refuses: each a Blender error report and the scene unchanged.
"""

import argparse
import math
import sys

import bpy
from mathutils import Matrix, Vector

ADDON = "skinfit_blender"


def args():
    argv = sys.argv[sys.argv.index("--") + 1 :] if "--" in sys.argv else []
    p = argparse.ArgumentParser()
    p.add_argument("--binary", required=True)
    p.add_argument("--zip", required=True)
    return p.parse_args(argv)


def check(condition, message):
    if not condition:
        raise AssertionError(message)
    print(f"ok: {message}")


def install(zip_path, binary):
    bpy.ops.preferences.addon_install(filepath=zip_path, overwrite=True)
    bpy.ops.preferences.addon_enable(module=ADDON)
    bpy.context.preferences.addons[ADDON].preferences.binary = binary


def clear_scene():
    """An empty scene (read_factory_settings would also reset the add-on preferences)."""
    for store in (bpy.data.objects, bpy.data.meshes, bpy.data.armatures, bpy.data.actions,
                  bpy.data.cameras, bpy.data.materials):
        for block in list(store):
            store.remove(block)
    scene = bpy.context.scene
    scene.render.fps = 24


def world_positions(obj, frames):
    """World-space evaluated positions of `obj` at each frame."""
    scene = bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(f)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        ev = obj.evaluated_get(depsgraph)
        mesh = ev.to_mesh()
        m = ev.matrix_world.copy()
        out.append([m @ v.co for v in mesh.vertices])
        ev.to_mesh_clear()
    return out


def erms(a, b):
    """skinfit's ERMS: 100·‖A − B‖_F / √(3NP)."""
    total = sum((p - q).length_squared for fa, fb in zip(a, b) for p, q in zip(fa, fb))
    count = 3 * len(a) * len(a[0])
    return 100.0 * math.sqrt(total / count)


def motion(a):
    """100·‖A − A_rest‖_F / √(3NP): how far the animation moves (the error of no skinning)."""
    return erms(a, [a[0]] * len(a))


def make_link(name, mesh):
    obj = bpy.data.objects.new(name, mesh)
    bpy.context.scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj


def tube(name, rings=24, sides=12, length=4.0, radius=0.4):
    verts, faces = [], []
    for r in range(rings + 1):
        z = length * r / rings
        for s in range(sides):
            a = 2 * math.pi * s / sides
            verts.append((radius * math.cos(a), radius * math.sin(a), z))
    for r in range(rings):
        for s in range(sides):
            a, b = r * sides + s, r * sides + (s + 1) % sides
            faces.append((a, b, b + sides, a + sides))
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(verts, [], faces)
    mesh.update()
    return make_link(name, mesh)


def shape_key_sample():
    """A sphere with three keyed shape keys (a stretch, a bend, a twist) over frames 1–24."""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=24, ring_count=12, radius=1.0)
    obj = bpy.context.active_object
    obj.name = "ShapeKeyBlob"
    obj.shape_key_add(name="Basis")
    stretch = obj.shape_key_add(name="stretch")
    bend = obj.shape_key_add(name="bend")
    twist = obj.shape_key_add(name="twist")
    for k, v in enumerate(obj.data.vertices):
        x, y, z = v.co
        stretch.data[k].co = (x, y, z * 1.8 if z > 0 else z)
        bend.data[k].co = (x + 0.8 * (z + 1) ** 2 / 4, y, z)
        a = 1.2 * (z + 1)
        twist.data[k].co = (x * math.cos(a) - y * math.sin(a), x * math.sin(a) + y * math.cos(a), z)
    keys = ((1, 0.0, 0.0, 0.0), (8, 1.0, 0.5, 0.3), (16, 0.2, 1.0, 1.0), (24, 0.0, 0.3, 0.0))
    for frame, s, b, t in keys:
        for key, value in ((stretch, s), (bend, b), (twist, t)):
            key.value = value
            key.keyframe_insert("value", frame=frame)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 24
    return obj


def modifier_sample():
    """A tube bent by a Simple Deform modifier whose angle is keyed, off the world origin."""
    obj = tube("BendingTube")
    obj.location = (1.0, -2.0, 0.5)
    obj.rotation_euler = (0.3, 0.0, 0.7)
    mod = obj.modifiers.new("bend", "SIMPLE_DEFORM")
    mod.deform_method = "BEND"
    mod.deform_axis = "X"
    for frame, angle in ((1, 0.0), (10, 1.2), (20, -0.6)):
        mod.angle = angle
        mod.keyframe_insert("angle", frame=frame)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 20
    return obj


def convert_and_check(obj, bones):
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    before = world_positions(obj, frames)
    frame_before = scene.frame_current
    objects_before = set(bpy.data.objects.keys())
    result = bpy.ops.object.skinfit_convert("EXEC_DEFAULT", bones=bones)
    check(result == {"FINISHED"}, f"{obj.name}: the operator finished")
    new = set(bpy.data.objects.keys()) - objects_before
    arm = bpy.data.objects[f"{obj.name}_rig"]
    conv = bpy.data.objects[f"{obj.name}_skinned"]
    check(new == {arm.name, conv.name}, f"{obj.name}: two new objects, the rig and the skinned mesh")
    check(arm.type == "ARMATURE" and len(arm.data.bones) == bones, f"{obj.name}: an armature with {bones} bones")
    check(len(conv.vertex_groups) == bones, f"{obj.name}: one vertex group per bone")
    mods = [m for m in conv.modifiers]
    check(len(mods) == 1 and mods[0].type == "ARMATURE" and mods[0].object == arm,
          f"{obj.name}: the copy has just an Armature modifier on the rig")
    check(conv.data.shape_keys is None, f"{obj.name}: the copy has no shape keys")
    action = arm.animation_data.action
    check(action is not None and action.frame_range[:] == (frames[0], frames[-1]),
          f"{obj.name}: the rig's action spans frames {frames[0]}–{frames[-1]}")
    check(obj.hide_get() and obj.name in bpy.data.objects, f"{obj.name}: the original is kept, hidden")
    check(scene.frame_current == frame_before, f"{obj.name}: the current frame is restored")
    check(len(obj.modifiers) + (1 if obj.data.shape_keys else 0) >= 1, f"{obj.name}: the original keeps its animation")
    gap = max(abs(x - y) for ra, rb in zip(conv.matrix_world, obj.matrix_world) for x, y in zip(ra, rb))
    check(gap < 1e-6, f"{obj.name}: the copy sits where the original does")
    reported = conv["skinfit_erms"]
    after = world_positions(conv, frames)
    measured = erms(before, after)
    moved = motion(before)
    print(f"{obj.name}: N {len(before[0])}, P {len(frames)}, B {bones}: motion {moved:.4f}, "
          f"skinfit ERMS {reported:.6f}, Blender ERMS {measured:.6f} "
          f"({100 * (measured - reported) / reported:+.3f} %)")
    check(reported < 0.25 * moved, f"{obj.name}: the skin explains the motion (ERMS {reported:.4f} < ¼ of {moved:.4f})")
    check(abs(measured - reported) <= 0.01 * reported,
          f"{obj.name}: Blender's ERMS {measured:.6f} within 1 % of skinfit's {reported:.6f}")
    # the original is untouched: the same positions as before the conversion
    obj.hide_set(False)
    again = world_positions(obj, frames)
    check(erms(before, again) == 0.0, f"{obj.name}: the original's animation is unchanged")
    return measured, reported


def snapshot():
    """What an operator that fails must leave as it was."""
    scene = bpy.context.scene
    return {
        "objects": sorted((o.name, o.type, o.hide_get(), tuple(o.matrix_world.col[3])) for o in bpy.data.objects),
        "meshes": sorted(bpy.data.meshes.keys()),
        "armatures": sorted(bpy.data.armatures.keys()),
        "actions": sorted(bpy.data.actions.keys()),
        "frame": scene.frame_current,
        "active": bpy.context.view_layer.objects.active.name if bpy.context.view_layer.objects.active else None,
    }


def expect_error(label, expected, **props):
    before = snapshot()
    try:
        bpy.ops.object.skinfit_convert("EXEC_DEFAULT", **props)
    except RuntimeError as e:
        message = str(e).strip()
    else:
        raise AssertionError(f"{label}: the operator did not fail")
    print(f"{label}: report {message!r}")
    check(expected in message and "Traceback" not in message, f"{label}: the report says {expected!r}")
    check(snapshot() == before, f"{label}: nothing in the scene changed")


def main():
    a = args()
    install(a.zip, a.binary)
    prefs = bpy.context.preferences.addons[ADDON].preferences

    clear_scene()
    convert_and_check(shape_key_sample(), bones=6)
    clear_scene()
    convert_and_check(modifier_sample(), bones=8)

    clear_scene()
    obj = shape_key_sample()
    prefs.binary = "/nonexistent/skinfit"
    expect_error("bad binary path", "skinfit binary not found")
    prefs.binary = a.binary
    expect_error("one-frame range", "needs at least 2", use_scene_range=False, frame_start=5, frame_end=5)
    expect_error("skinfit's own error", "bones", bones=100000)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    bpy.context.scene.collection.objects.link(cam)
    bpy.context.view_layer.objects.active = cam
    expect_error("not a mesh", "not a mesh")
    bpy.context.view_layer.objects.active = obj
    print("all add-on checks passed")


main()
