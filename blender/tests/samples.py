"""Animations for the add-on's tests, built in Blender: shape keys on a sphere and a Simple
Deform modifier with a keyed angle on a moved, rotated tube; and the measures the tests use."""

import math

import bpy


def clear_scene():
    """An empty scene (read_factory_settings would also reset the add-on preferences)."""
    for store in (
        bpy.data.objects,
        bpy.data.meshes,
        bpy.data.armatures,
        bpy.data.actions,
        bpy.data.cameras,
        bpy.data.materials,
    ):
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
