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


def rigged_shape_key_sample():
    """A tube skinned to a chain of three bones (smooth weights along it), the bones keyed,
    with two shape keys that each move one rigid part bound wholly to one bone: the bottom
    rings slide along X (bone 0), the top rings along Y and Z (bone 2). One loose
    vertex has no weights (the Armature modifier leaves it where it is). Frames 1–20."""
    obj = tube("RiggedTube")
    mesh = obj.data
    loose = len(mesh.vertices)
    mesh.vertices.add(1)
    mesh.vertices[loose].co = (1.5, 0.0, 2.0)
    arm_data = bpy.data.armatures.new("Chain")
    arm = bpy.data.objects.new("Chain", arm_data)
    bpy.context.scene.collection.objects.link(arm)
    arm.location = (0.5, 0.0, -0.25)  # the mesh sits off the armature's origin: M ≠ I
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    names, parent = [], None
    for k in range(3):
        b = arm_data.edit_bones.new(f"bone{k}")
        b.head, b.tail = (0.0, 0.0, 4.0 * k / 3), (0.0, 0.0, 4.0 * (k + 1) / 3)
        b.parent, b.use_connect = parent, parent is not None
        parent = b
        names.append(b.name)
    bpy.ops.object.mode_set(mode="OBJECT")
    groups = [obj.vertex_groups.new(name=n) for n in names]
    for v in mesh.vertices[:loose]:
        z = v.co.z
        if z <= 0.5:
            groups[0].add([v.index], 1.0, "REPLACE")
        elif z >= 3.5:
            groups[2].add([v.index], 1.0, "REPLACE")
        else:  # smooth blends of neighbouring bones in between
            u = (z - 0.5) / 3.0 * 2.0
            k = min(int(u), 1)
            t = u - k
            groups[k].add([v.index], 1.0 - t, "REPLACE")
            groups[k + 1].add([v.index], t, "REPLACE")
    mod = obj.modifiers.new("Armature", "ARMATURE")
    mod.object = arm
    obj.parent = arm
    obj.matrix_parent_inverse = arm.matrix_world.inverted()
    obj.shape_key_add(name="Basis")
    slide = obj.shape_key_add(name="slide")
    lift = obj.shape_key_add(name="lift")
    for v in mesh.vertices[:loose]:
        x, y, z = v.co
        if z <= 0.2:
            slide.data[v.index].co = (x + 0.3, y, z)
        if z >= 3.8:  # shape keys blend linearly: a translation stays rigid at every value
            lift.data[v.index].co = (x, y + 0.25, z + 0.15)
    for frame, s, t in ((1, 0.0, 0.0), (7, 1.0, 0.2), (14, 0.3, 1.0), (20, 0.0, 0.0)):
        slide.value, lift.value = s, t
        slide.keyframe_insert("value", frame=frame)
        lift.keyframe_insert("value", frame=frame)
    for frame, a, b in ((1, 0.0, 0.0), (10, 0.6, -0.4), (20, -0.3, 0.5)):
        arm.pose.bones["bone1"].rotation_mode = "XYZ"
        arm.pose.bones["bone2"].rotation_mode = "XYZ"
        arm.pose.bones["bone1"].rotation_euler = (a, 0.0, 0.0)
        arm.pose.bones["bone2"].rotation_euler = (0.0, b, 0.2 * a)
        arm.pose.bones["bone1"].keyframe_insert("rotation_euler", frame=frame)
        arm.pose.bones["bone2"].keyframe_insert("rotation_euler", frame=frame)
    scene = bpy.context.scene
    scene.frame_start, scene.frame_end = 1, 20
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    return obj
