"""Renders a skinned glTF's rig inside its mesh with Blender (Cycles, CPU, headless): the mesh
half transparent, a red stick from each joint to each child joint and a sphere on every joint,
posed at one keyframe, seen from the side (along the thinner horizontal axis) or from the top
(which shows whether the joints also lie inside the body across it).

    blender -b --factory-startup --python benches/blender_render_rig.py -- IN.glb OUT.png [KEY [side|top]]
"""

import math
import sys

import numpy as np

np.bool = bool  # Blender 3.4's glTF importer still uses the alias NumPy 1.24 removed

import bpy  # noqa: E402
from mathutils import Vector  # noqa: E402


def material(name, rgba, alpha):
    m = bpy.data.materials.new(name)
    m.use_nodes = True
    bsdf = m.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = rgba
    bsdf.inputs["Alpha"].default_value = alpha
    if alpha >= 1.0:
        bsdf.inputs["Emission"].default_value = rgba
        bsdf.inputs["Emission Strength"].default_value = 1.0
    m.blend_method = "BLEND"
    return m


def main():
    argv = sys.argv[sys.argv.index("--") + 1:]
    glb, png = argv[0], argv[1]
    key = int(argv[2]) if len(argv) > 2 else 10
    view = argv[3] if len(argv) > 3 else "side"
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.import_scene.gltf(filepath=glb, bone_heuristic="TEMPERANCE")
    scene = bpy.context.scene
    frames = sorted({k.co[0] for a in bpy.data.actions for c in a.fcurves for k in c.keyframe_points})
    f = frames[min(key, len(frames) - 1)]
    scene.frame_set(int(math.floor(f)), subframe=f - math.floor(f))
    skin_mat = material("skin", (0.8, 0.8, 0.85, 1.0), 0.25)
    bone_mat = material("bone", (0.9, 0.05, 0.05, 1.0), 1.0)
    meshes = [o for o in scene.objects if o.type == "MESH"]
    for o in meshes:
        o.data.materials.clear()
        o.data.materials.append(skin_mat)
    deps = bpy.context.evaluated_depsgraph_get()
    pts = []
    for o in meshes:
        ev = o.evaluated_get(deps)
        pts += [ev.matrix_world @ v.co for v in ev.to_mesh().vertices]
    lo = Vector([min(p[i] for p in pts) for i in range(3)])
    hi = Vector([max(p[i] for p in pts) for i in range(3)])
    size = (hi - lo).length
    radius = 0.006 * size
    for arm in [o for o in scene.objects if o.type == "ARMATURE"]:
        for pb in arm.pose.bones:
            head = arm.matrix_world @ pb.head
            bpy.ops.mesh.primitive_uv_sphere_add(radius=2 * radius, location=head)
            bpy.context.object.data.materials.append(bone_mat)
            if pb.parent is None:
                continue
            start = arm.matrix_world @ pb.parent.head
            d = head - start
            if d.length == 0:
                continue
            bpy.ops.mesh.primitive_cylinder_add(radius=radius, depth=d.length, location=(start + head) / 2)
            cyl = bpy.context.object
            cyl.rotation_mode = "QUATERNION"
            cyl.rotation_quaternion = Vector((0, 0, 1)).rotation_difference(d)
            cyl.data.materials.append(bone_mat)
    # orthographic: from the side, looking along the thinner horizontal axis, or from above
    # with the longer horizontal axis across the picture
    centre = (lo + hi) / 2
    cam = bpy.data.objects.new("cam", bpy.data.cameras.new("cam"))
    scene.collection.objects.link(cam)
    cam.data.type = "ORTHO"
    along_x = hi.x - lo.x < hi.y - lo.y
    width = hi.y - lo.y if along_x else hi.x - lo.x
    height = hi.z - lo.z if view == "side" else (hi.x - lo.x if along_x else hi.y - lo.y)
    cam.data.ortho_scale = 1.1 * max(width, height)
    if view == "top":
        cam.location = centre + Vector((0, 0, 2 * size))
        cam.rotation_euler = (0, 0, math.pi / 2 if along_x else 0)
    elif along_x:
        cam.location = centre + Vector((2 * size, 0, 0))
        cam.rotation_euler = (math.pi / 2, 0, math.pi / 2)
    else:
        cam.location = centre + Vector((0, -2 * size, 0))
        cam.rotation_euler = (math.pi / 2, 0, 0)
    scene.camera = cam
    world = bpy.data.worlds.new("w")
    world.color = (1, 1, 1)
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (1, 1, 1, 1)
    scene.world = world
    sun = bpy.data.objects.new("sun", bpy.data.lights.new("sun", "SUN"))
    sun.rotation_euler = (math.pi / 2.5, 0, 0.3)
    scene.collection.objects.link(sun)
    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = 8
    scene.cycles.use_denoising = False
    scene.render.resolution_x = 800
    scene.render.resolution_y = int(800 * min(1.0, height / max(width, 1e-9))) + 40
    scene.render.filepath = png
    bpy.ops.render.render(write_still=True)


main()
