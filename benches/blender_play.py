"""Blender plays a skinned glTF: imports it headless, describes its armatures and writes the
world-space positions of every skinned mesh at each keyframe as PC2 (glTF axes, Y up).

    blender -b --factory-startup --python benches/blender_play.py -- IN.glb OUT.pc2 [OUT.json] [HEURISTIC]

HEURISTIC is the importer's bone_heuristic (BLENDER, TEMPERANCE: a bone with one child has its
tail on the child's head, FORTUNE); default TEMPERANCE.

The JSON (or stdout) says how many armatures came in, each bone's parent, whether Blender marked
it connected (use_connect) and how far its head lies from its parent's tail.
"""

import json
import os
import sys

import numpy as np

np.bool = bool  # Blender 3.4's glTF importer still uses the alias NumPy 1.24 removed

import bpy  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers"))
from peerlib import write_pc2  # noqa: E402


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    glb, out_pc2 = argv[0], argv[1]
    bpy.ops.wm.read_factory_settings(use_empty=True)
    heuristic = argv[3] if len(argv) > 3 else "TEMPERANCE"
    bpy.ops.import_scene.gltf(filepath=glb, bone_heuristic=heuristic)
    scene = bpy.context.scene
    armatures = [o for o in scene.objects if o.type == "ARMATURE"]
    bones = []
    for arm in armatures:
        for b in arm.data.bones:
            gap = None
            if b.parent is not None:
                gap = float((b.head_local - b.parent.tail_local).length)
            bones.append({"armature": arm.name, "bone": b.name,
                          "parent": b.parent.name if b.parent else None,
                          "use_connect": bool(b.use_connect), "head_to_parent_tail": gap})
    meshes = [o for o in scene.objects if o.type == "MESH" and o.find_armature() is not None]
    # the keyframe frames of the actions, in order: one per glTF sample time
    frames = sorted({k.co[0] for a in bpy.data.actions for c in a.fcurves for k in c.keyframe_points})
    out = []
    for f in frames:
        scene.frame_set(int(np.floor(f)), subframe=float(f - np.floor(f)))
        deps = bpy.context.evaluated_depsgraph_get()
        pts = []
        for o in meshes:
            ev = o.evaluated_get(deps)
            m = ev.to_mesh()
            co = np.empty(3 * len(m.vertices))
            m.vertices.foreach_get("co", co)
            co = co.reshape(-1, 3)
            mw = np.array(ev.matrix_world)
            w = co @ mw[:3, :3].T + mw[:3, 3]
            pts.append(np.stack([w[:, 0], w[:, 2], -w[:, 1]], axis=1))  # Blender Z up → glTF Y up
            ev.to_mesh_clear()
        out.append(np.concatenate(pts))
    data = np.asarray(out, dtype="<f4")
    write_pc2(out_pc2, data)
    summary = {"bone_heuristic": heuristic, "armatures": len(armatures), "bones": len(bones), "frames": len(frames),
               "vertices": int(data.shape[1]),
               "connected": sum(b["use_connect"] for b in bones),
               "roots": sum(b["parent"] is None for b in bones),
               "worst_head_to_parent_tail": max((b["head_to_parent_tail"] or 0.0) for b in bones) if bones else None,
               "bone_list": bones}
    text = json.dumps(summary, indent=1)
    if len(argv) > 2:
        with open(argv[2], "w") as fh:
            fh.write(text)
    print(text)


main()
