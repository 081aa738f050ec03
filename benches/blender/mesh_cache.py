"""A point cache converted inside Blender, as a user would: the rest OBJ imported, the PC2 on
it through a Mesh Cache modifier, then Object ▸ Animation ▸ Convert to Skinned (skinfit).
Run by benches/blender/horse.sh:

    blender -b --factory-startup --python-exit-code 1 --python benches/blender/mesh_cache.py -- \
        --obj REST.obj --pc2 FRAMES.pc2 --binary skinfit --zip skinfit_blender.zip --bones 20

Prints the figures skinfit reported, the ERMS of Blender's own evaluation of the converted
object against the cache's frames, and the time the operator took (export + skinfit + import).
"""

import argparse
import math
import struct
import sys
import time

import bpy


def main():
    argv = sys.argv[sys.argv.index("--") + 1 :]
    p = argparse.ArgumentParser()
    for name in ("--obj", "--pc2", "--binary", "--zip"):
        p.add_argument(name, required=True)
    p.add_argument("--bones", type=int, default=20)
    p.add_argument("--method", default="reduced")
    p.add_argument("--skeleton", action="store_true")
    a = p.parse_args(argv)

    bpy.ops.preferences.addon_install(filepath=a.zip, overwrite=True)
    bpy.ops.preferences.addon_enable(module="skinfit_blender")
    bpy.context.preferences.addons["skinfit_blender"].preferences.binary = a.binary
    for o in list(bpy.data.objects):
        bpy.data.objects.remove(o)

    with open(a.pc2, "rb") as f:
        _, _, points, start, _rate, samples = struct.unpack("<12siiffi", f.read(32))
        frames = [struct.unpack(f"<{3 * points}f", f.read(12 * points)) for _ in range(samples)]
    # no axis conversion: Blender sees the file's coordinates, as the command line does
    if hasattr(bpy.ops.wm, "obj_import"):
        bpy.ops.wm.obj_import(filepath=a.obj, forward_axis="Y", up_axis="Z")
    else:
        bpy.ops.import_scene.obj(filepath=a.obj, axis_forward="Y", axis_up="Z", split_mode="OFF")
    obj = bpy.context.selected_objects[0]
    bpy.context.view_layer.objects.active = obj
    if len(obj.data.vertices) != points:
        raise SystemExit(f"the OBJ has {len(obj.data.vertices)} vertices, the cache {points}")
    mod = obj.modifiers.new("cache", "MESH_CACHE")
    mod.cache_format = "PC2"
    mod.filepath = a.pc2
    scene = bpy.context.scene
    scene.render.fps = 24
    scene.frame_start, scene.frame_end = int(start), int(start) + samples - 1

    def evaluated(o, frame):
        scene.frame_set(frame)
        ev = o.evaluated_get(bpy.context.evaluated_depsgraph_get())
        m = ev.to_mesh()
        co = [c for v in m.vertices for c in v.co]
        ev.to_mesh_clear()
        return co

    def erms(reference, o):
        total = 0.0
        for k, ref in enumerate(reference):
            co = evaluated(o, scene.frame_start + k)
            total += sum((x - y) ** 2 for x, y in zip(ref, co))
        return 100 * math.sqrt(total / (3 * points * samples))

    check = erms(frames, obj)
    print(f"Mesh Cache playback against the PC2 frames: ERMS {check:.3g}")
    if check > 1e-6:
        raise SystemExit("the Mesh Cache modifier does not play the cache back as stored")

    t0 = time.monotonic()
    bpy.ops.object.skinfit_convert("EXEC_DEFAULT", bones=a.bones, method=a.method, skeleton=a.skeleton)
    seconds = time.monotonic() - t0
    conv = bpy.data.objects[f"{obj.name}_skinned"]
    measured = erms(frames, conv)
    print(f"RESULT vertices {points} frames {samples} bones {a.bones} method {a.method}")
    print(
        f"RESULT skinfit_erms {conv['skinfit_erms']:.6f} skinfit_erms_diag {conv['skinfit_erms_diag']:.6f} "
        f"skinfit_disper {conv['skinfit_disper']:.6f}"
    )
    print(f"RESULT blender_erms {measured:.6f}")
    if a.skeleton:
        bones = conv.parent.data.bones
        roots = sum(1 for b in bones if b.parent is None)
        connected = sum(1 for b in bones if b.use_connect)
        print(f"RESULT skeleton roots {roots} connected {connected} of {len(bones) - roots} child bones")
    print(f"RESULT operator_seconds {seconds:.2f}")


main()
