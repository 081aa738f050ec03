"""Headless test of the add-on, run by blender/tests/run.sh:

    blender -b --factory-startup --python-exit-code 1 --python blender/tests/test_addon.py -- \
        --binary target/release/skinfit --zip target/skinfit_blender.zip

Installs the zip, then on two animations built by samples.py — shape keys on a sphere, and a Simple
Deform modifier with a keyed angle on a moved, rotated tube; the tube again with `--skeleton`
(one root, the bones connected where the file's joints chain); the sphere with an error budget
(`--max-error`: the bones the search chose; `--max-distance` missed within `--max-bones 2`:
exit status 3, a warning and the result imported) — converts the mesh and checks that
the converted object's evaluated vertices over the frame range are the original's up to the
error skinfit reported (E_RMS of Blender's own evaluation within 1 % of skinfit's), and that the
rig is what the add-on promises; that the rig of a skinned glTF with a bone hierarchy (the shipped
RiggedSimple) plays its skin; Keep Armature on a skinned tube whose shape keys move rigid parts
(exact) and on the shipped RobotExpressive through Blender's glTF importer (its face's
expressions keyed), and what Keep Armature refuses. Then a bad binary path, a non-mesh object, a one-frame range and
an input skinfit itself refuses: each a Blender error report and the scene unchanged.
"""

import argparse
import math
import os
import sys

import bpy

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from samples import (
    clear_scene,
    erms,
    modifier_sample,
    motion,
    rigged_shape_key_sample,
    shape_key_sample,
    world_positions,
)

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


def convert_and_check(obj, bones=None, **options):
    """Converts `obj` (with `bones`, or the number an error target's search chose when None)."""
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    before = world_positions(obj, frames)
    frame_before = scene.frame_current
    objects_before = set(bpy.data.objects.keys())
    if bones is not None:
        options["bones"] = bones
    result = bpy.ops.object.skinfit_convert("EXEC_DEFAULT", **options)
    check(result == {"FINISHED"}, f"{obj.name}: the operator finished")
    conv = bpy.data.objects[f"{obj.name}_skinned"]
    if bones is None:
        bones = conv["skinfit_bones"]
        print(f"{obj.name}: the search chose {bones} bones")
    new = set(bpy.data.objects.keys()) - objects_before
    arm = bpy.data.objects[f"{obj.name}_rig"]
    check(new == {arm.name, conv.name}, f"{obj.name}: two new objects, the rig and the skinned mesh")
    check(
        arm.type == "ARMATURE" and len(arm.data.bones) == bones, f"{obj.name}: an armature with {bones} bones"
    )
    check(len(conv.vertex_groups) == bones, f"{obj.name}: one vertex group per bone")
    mods = [m for m in conv.modifiers]
    check(
        len(mods) == 1 and mods[0].type == "ARMATURE" and mods[0].object == arm,
        f"{obj.name}: the copy has just an Armature modifier on the rig",
    )
    check(conv.data.shape_keys is None, f"{obj.name}: the copy has no shape keys")
    action = arm.animation_data.action
    check(
        action is not None and action.frame_range[:] == (frames[0], frames[-1]),
        f"{obj.name}: the rig's action spans frames {frames[0]}–{frames[-1]}",
    )
    check(obj.hide_get() and obj.name in bpy.data.objects, f"{obj.name}: the original is kept, hidden")
    check(scene.frame_current == frame_before, f"{obj.name}: the current frame is restored")
    check(
        len(obj.modifiers) + (1 if obj.data.shape_keys else 0) >= 1,
        f"{obj.name}: the original keeps its animation",
    )
    gap = max(abs(x - y) for ra, rb in zip(conv.matrix_world, obj.matrix_world) for x, y in zip(ra, rb))
    check(gap < 1e-6, f"{obj.name}: the copy sits where the original does")
    reported = conv["skinfit_erms"]
    after = world_positions(conv, frames)
    measured = erms(before, after)
    moved = motion(before)
    print(
        f"{obj.name}: N {len(before[0])}, P {len(frames)}, B {bones}: motion {moved:.4f}, "
        f"skinfit ERMS {reported:.6f}, Blender ERMS {measured:.6f} "
        f"({100 * (measured - reported) / reported:+.3f} %)"
    )
    check(
        reported < 0.25 * moved,
        f"{obj.name}: the skin explains the motion (ERMS {reported:.4f} < ¼ of {moved:.4f})",
    )
    check(
        abs(measured - reported) <= 0.01 * reported,
        f"{obj.name}: Blender's ERMS {measured:.6f} within 1 % of skinfit's {reported:.6f}",
    )
    # the original is untouched: the same positions as before the conversion
    obj.hide_set(False)
    again = world_positions(obj, frames)
    check(erms(before, again) == 0.0, f"{obj.name}: the original's animation is unchanged")
    return conv


def skeleton_check(conv):
    """A `--skeleton` result: one root, every other bone a child, and each bone with a child
    whose joint lies on its +Y axis (the file's rest frames turn +Y toward the main child) has
    its tail on that joint with that child connected, and no other child connected."""
    bones = conv.parent.data.bones
    roots = [b for b in bones if b.parent is None]
    check(len(roots) == 1, f"{conv.name}: the skeleton has one root ({len(roots)})")
    size = max(conv.dimensions)
    connected = 0
    for b in bones:
        on_axis = []
        for child in b.children:
            offset = b.matrix_local.inverted() @ child.matrix_local.translation
            if offset.y > 0 and offset.xz.length <= 1e-4 * offset.y:
                on_axis.append(child.name)
        for child in b.children:
            if on_axis and child.name == on_axis[0]:
                connected += 1
                gap = (b.tail_local - child.head_local).length
                check(child.use_connect and gap <= 1e-5 * size, f"{child.name}: connected to {b.name}")
            else:
                check(not child.use_connect, f"{child.name}: off {b.name}'s axis, not connected")
    print(f"{conv.name}: {len(bones)} bones, {connected} connected to their parent")
    check(connected >= 1, f"{conv.name}: the chain has connected bones")


def hierarchy_check():
    """The rig of a skinned glTF with a bone hierarchy and rotated bind poses (the shipped
    RiggedSimple, 2 joints, not skinfit's output): Blender's Armature modifier against the
    file's skin, v' = Σ_j w_j S_j v / Σ_j w_j, at every key time."""
    from mathutils import Vector
    from skinfit_blender import glb, rig

    path = os.path.join(os.path.dirname(__file__), "..", "..", "samples", "RiggedSimple", "RiggedSimple.glb")
    skinned = glb.SkinnedMesh(glb.Glb.read(path))
    check(skinned.joint_parents == [-1, 0], "RiggedSimple: the second joint is the first's child")
    clear_scene()
    mesh = bpy.data.meshes.new("RiggedSimple")
    mesh.from_pydata([tuple(p) for p in skinned.rest], [], [])
    source = bpy.data.objects.new("source", bpy.data.meshes.new("empty"))
    bpy.context.scene.collection.objects.link(source)
    fps = bpy.context.scene.render.fps
    arm, obj, _ = rig.build(bpy.context, source, mesh, skinned, lambda t: t * fps, "RiggedSimple")
    check(arm.data.bones[1].parent == arm.data.bones[0], "RiggedSimple: the bones keep the hierarchy")
    worst, extent = 0.0, 0.0
    for k, t in enumerate(skinned.times):
        frame = t * fps
        bpy.context.scene.frame_set(math.floor(frame), subframe=frame - math.floor(frame))
        ev = obj.evaluated_get(bpy.context.evaluated_depsgraph_get())
        posed = ev.to_mesh()
        for v, p, influences in zip(posed.vertices, skinned.rest, skinned.influences):
            rest = Vector(p).to_4d()
            total = sum(w for _, w in influences)
            want = sum((skinned.skin_matrix(k, j) @ rest * w for j, w in influences), Vector((0, 0, 0, 0)))
            worst = max(worst, (v.co - want.to_3d() / total).length)
            extent = max(extent, (v.co - Vector(p)).length)
        ev.to_mesh_clear()
    print(
        f"RiggedSimple: {len(skinned.times)} key times, largest gap {worst:.3g} (vertices move up to {extent:.3g})"
    )
    check(extent > 0.5 and worst < 1e-4 * extent, "RiggedSimple: the armature plays the file's skin")

    # a rig that fails half-way (a weight on a joint that does not exist) leaves nothing
    before = snapshot()
    skinned.influences[0] = [(99, 1.0)]
    try:
        rig.build(bpy.context, source, bpy.data.meshes.new("broken"), skinned, lambda t: t * fps, "broken")
    except IndexError:
        pass
    else:
        raise AssertionError("a weight on joint 99 of 2 was accepted")
    bpy.data.meshes.remove(bpy.data.meshes["broken"])
    check(snapshot() == before, "a rig that fails half-way removes what it had made")


def without_shape_keys(obj, frames):
    """`obj`'s world positions at `frames` with its shape keys muted: the error of dropping them."""
    keys = obj.data.shape_keys.key_blocks[1:]
    for k in keys:
        k.mute = True
    try:
        return world_positions(obj, frames)
    finally:
        for k in keys:
            k.mute = False


def keep_armature_check():
    """Keep Armature on a skinned tube whose two shape keys each move one rigid part: two new
    bones on the same armature, the old bones and their keys as they were, the vertices the
    shape keys do not move on their groups exactly, and Blender's playback of the copy within
    10⁻³ of the shape keys' own motion of the original's (and of what skinfit reported)."""
    clear_scene()
    obj = rigged_shape_key_sample()
    arm = obj.modifiers["Armature"].object
    scene = bpy.context.scene
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    before = world_positions(obj, frames)
    old_bones = [(b.name, b.parent.name if b.parent else None, b.matrix_local.copy()) for b in arm.data.bones]

    def keys(action):
        return {
            (c.data_path, c.array_index): [tuple(k.co) for k in c.keyframe_points] for c in action.fcurves
        }

    old_keys = keys(arm.animation_data.action)
    old_groups = [sorted((obj.vertex_groups[g.group].name, g.weight) for g in v.groups) for v in obj.data.vertices]
    dropped = erms(before, without_shape_keys(obj, frames))

    result = bpy.ops.object.skinfit_convert("EXEC_DEFAULT", keep_armature=True, bones=2)
    check(result == {"FINISHED"}, "keep armature: the operator finished")
    conv = bpy.data.objects[f"{obj.name}_skinned"]
    check([o for o in bpy.data.objects if o.type == "ARMATURE"] == [arm], "keep armature: no new armature")
    check(conv.modifiers["Armature"].object == arm, "keep armature: the copy is deformed by the same armature")
    check(conv.data.shape_keys is None, "keep armature: the copy has no shape keys")
    check(obj.hide_get() and obj.data.shape_keys is not None, "keep armature: the original is kept, hidden")
    bones = list(arm.data.bones)
    check(len(bones) == len(old_bones) + 2, f"keep armature: two bones added ({len(bones)} in all)")
    for (name, parent, rest), b in zip(old_bones, bones):
        same = b.name == name and (b.parent.name if b.parent else None) == parent
        check(same and b.matrix_local == rest, f"keep armature: bone {name} as it was")
    for b in bones[len(old_bones) :]:
        check(b.parent is not None and b.use_deform, f"keep armature: new bone {b.name} hangs under {b.parent.name}")
    now = keys(arm.animation_data.action)
    check(
        all(now.get(k) == v for k, v in old_keys.items()),
        "keep armature: the old bones' keys as they were",
    )
    check(len(now) == len(old_keys) + 2 * 7, "keep armature: a location and a rotation per new bone")
    moved_by_keys = {
        i
        for k in obj.data.shape_keys.key_blocks[1:]
        for i, (a, b) in enumerate(zip(k.data, obj.data.shape_keys.reference_key.data))
        if a.co != b.co
    }
    kept = all(
        sorted((conv.vertex_groups[g.group].name, g.weight) for g in v.groups) == old_groups[v.index]
        for v in conv.data.vertices
        if v.index not in moved_by_keys
    )
    check(kept, f"keep armature: the {len(old_groups) - len(moved_by_keys)} vertices no shape key moves keep their groups")
    after = world_positions(conv, frames)
    measured, reported = erms(before, after), conv["skinfit_erms"]
    print(
        f"keep armature: shape-key motion {dropped:.4f} (skinfit {conv['skinfit_dropped_erms']:.4f}), "
        f"skinfit ERMS {reported:.3g}, Blender ERMS {measured:.3g}"
    )
    check(dropped > 1.0, f"keep armature: the shape keys move the mesh ({dropped:.4f})")
    check(
        abs(conv["skinfit_dropped_erms"] - dropped) <= 0.01 * dropped,
        "keep armature: skinfit's error of dropping the shape keys is Blender's",
    )
    check(measured <= 1e-3 * dropped, f"keep armature: Blender plays the new bones within 10⁻³ ({measured:.3g})")
    check(abs(measured - reported) <= 0.01 * reported + 1e-5, "keep armature: Blender's ERMS is skinfit's")

    # what Keep Armature refuses, naming the problem, the scene unchanged
    obj.hide_set(False)
    bpy.context.view_layer.objects.active = obj
    group = obj.vertex_groups["bone2"]
    top = [v.index for v in obj.data.vertices if v.co.z >= 3.8]
    group.remove(top)
    expect_error("keep armature, a moved vertex without weights", "no weight on a deform bone", keep_armature=True)
    clear_scene()
    shape_key_sample()
    expect_error("keep armature without an armature", "no Armature modifier", keep_armature=True)


def robot_check():
    """Keep Armature on a real model: the shipped RobotExpressive (CC0) as Blender's glTF
    importer brings it in, its face (a mesh on an empty below the head bone, no Armature
    modifier) with its three expressions keyed over the clip (each a sine bump over a third of
    it, as the CLI's test does), 6 new bones: Blender's playback of the converted face within
    0.1 of the error of dropping the expressions, and skinfit's ratio of the two Blender's."""
    import numpy as np

    np.bool = bool  # Blender 3.4's glTF importer still uses the alias NumPy 1.24 removed
    clear_scene()
    path = os.path.join(os.path.dirname(__file__), "..", "..", "samples", "RobotExpressive", "RobotExpressive.glb")
    bpy.ops.import_scene.gltf(filepath=path)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 60

    def moves(o):
        keys = o.data.shape_keys
        return any(
            a.co != b.co for k in keys.key_blocks[1:] for a, b in zip(k.data, keys.reference_key.data)
        )

    faces = [o for o in bpy.data.objects if o.type == "MESH" and o.data.shape_keys and moves(o)]
    check(len(faces) == 1, f"RobotExpressive: one mesh whose expressions move it ({[o.name for o in faces]})")
    face = faces[0]
    expressions = face.data.shape_keys.key_blocks[1:]
    for f in range(scene.frame_start, scene.frame_end + 1):
        u = (f - scene.frame_start) / (scene.frame_end - scene.frame_start)
        for k, key in enumerate(expressions):
            key.value = math.sin(math.pi * min(max(3 * u - k, 0.0), 1.0))
            key.keyframe_insert("value", frame=f)
    frames = list(range(scene.frame_start, scene.frame_end + 1))
    before = world_positions(face, frames)
    dropped = erms(before, without_shape_keys(face, frames))
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    bpy.context.view_layer.objects.active = face
    arm = next(o for o in bpy.data.objects if o.type == "ARMATURE")
    bones_before = len(arm.data.bones)
    result = bpy.ops.object.skinfit_convert("EXEC_DEFAULT", keep_armature=True, bones=6)
    check(result == {"FINISHED"}, "RobotExpressive: the operator finished")
    conv = bpy.data.objects[f"{face.name}_skinned"]
    check(len(arm.data.bones) == bones_before + 6, f"RobotExpressive: 6 bones added to {arm.name}")
    check(conv.modifiers["Armature"].object == arm, "RobotExpressive: the face is skinned to the robot's armature")
    after = world_positions(conv, frames)
    measured, reported = erms(before, after), conv["skinfit_erms"]
    print(
        f"RobotExpressive face: N {len(before[0])}, P {len(frames)}: expressions dropped ERMS {dropped:.4f} "
        f"(skinfit {conv['skinfit_dropped_erms']:.4f}), 6 new bones: skinfit ERMS {reported:.4g}, "
        f"Blender ERMS {measured:.4g}, ratio {measured / dropped:.4f}"
    )
    check(measured <= 0.1 * dropped, f"RobotExpressive: within 0.1 of dropping the expressions ({measured / dropped:.4f})")
    # skinfit measures in the armature's space, which Blender's importer scales by 100 here
    ours, theirs = measured / dropped, reported / conv["skinfit_dropped_erms"]
    check(abs(ours - theirs) <= 0.01 * theirs, "RobotExpressive: Blender's error ratio within 1 % of skinfit's")


def snapshot():
    """What an operator that fails must leave as it was."""
    scene = bpy.context.scene
    return {
        "objects": sorted(
            (o.name, o.type, o.hide_get(), tuple(o.matrix_world.col[3])) for o in bpy.data.objects
        ),
        "meshes": sorted(bpy.data.meshes.keys()),
        "armatures": sorted(bpy.data.armatures.keys()),
        "actions": sorted(bpy.data.actions.keys()),
        "frame": scene.frame_current,
        "active": bpy.context.view_layer.objects.active.name
        if bpy.context.view_layer.objects.active
        else None,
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
    # more than 4 influences (JOINTS_1/WEIGHTS_1 in the file), the linear method with smoothness
    obj = convert_and_check(shape_key_sample(), bones=8, max_influences=6, method="linear", smooth=0.01)
    most = max(len(v.groups) for v in obj.data.vertices)
    print(f"{obj.name}: up to {most} bones on a vertex")
    check(4 < most <= 6, "with 6 influences some vertices have more than 4 bones, none more than 6")

    # restarts reach the command line (and skinfit takes them)
    runner = sys.modules[f"{ADDON}.runner"]
    line = runner.compress_args("skinfit", "a.pc2", "a.obj", "a.glb", "r.json", dict(
        budget="BONES", bones=6, max_influences=4, method="reduced", iterations=30,
        lbfgs_iterations=300, seed=0, restarts=3, fps=24.0, smooth=0.0, skeleton=False))
    at = line.index("--restarts")
    check(line[at + 1] == "3", "the Restarts setting is passed as --restarts")
    clear_scene()
    convert_and_check(shape_key_sample(), bones=6, restarts=2)

    # --skeleton: a joint tree with fixed bone lengths, on the bending tube (a chain)
    clear_scene()
    conv = convert_and_check(modifier_sample(), bones=6, skeleton=True)
    check(conv["skinfit_skeleton"], "the skeleton option is recorded")
    skeleton_check(conv)

    # an error budget: the fewest bones whose RMS error is at most 0.004 (model units)
    clear_scene()
    conv = convert_and_check(shape_key_sample(), budget="MAX_ERROR", bound="0.004", max_bones=16)
    rms = conv["skinfit_rms"]
    check(
        conv["skinfit_target_met"] and rms <= 0.004 and conv["skinfit_target"] == "--max-error 0.004",
        f"the target is met (RMS {rms:.6f} ≤ 0.004) with {conv['skinfit_bones']} bones",
    )
    # a target that cannot be met within --max-bones (exit status 3): a warning, the best file
    # imported all the same
    clear_scene()
    conv = convert_and_check(shape_key_sample(), budget="MAX_DISTANCE", bound="0.01%", max_bones=2)
    warning = conv.get("skinfit_warning", "")
    print(f"missed target: warning {warning!r}")
    check(
        not conv["skinfit_target_met"] and "--max-distance 0.01%" in warning and "not met" in warning,
        "a missed target is imported, with skinfit's line naming the target",
    )
    check(conv["skinfit_bones"] <= 2, "the search stayed within --max-bones 2")

    hierarchy_check()
    keep_armature_check()
    robot_check()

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
