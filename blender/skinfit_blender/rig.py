"""Builds the Blender rig of a skinfit result: an armature with one bone per joint, the
mesh with one vertex group per bone and an Armature modifier, and an action with the bone keys.

Bone math (all in armature space, which is the source object's local space):
the Armature modifier moves a vertex by Σ_j w_j P_j R_j⁻¹, with R_j the bone's rest matrix
(`bone.matrix_local`) and P_j its posed matrix, P_j = P_parent (R_parent⁻¹ R_j) L_j for a bone
with a parent (P_j = R_j L_j for a root), L_j the pose bone's local loc/rot/scale. skinfit's
file moves it by Σ_j w_j S_j with S_j = G_j IBM_j. So P_j = S_j R_j, and
L_j = (R_parent⁻¹ R_j)⁻¹ P_parent⁻¹ P_j (L_j = R_j⁻¹ P_j for a root), whatever R_j is.
R_j is the joint's bind pose inv(IBM_j) without scale, so that a bone sits where its joint does.
A joint with a child on its +Y axis (a `--skeleton` rig turns +Y toward its main child) gets
its tail on that child's head and that child is connected (a bone has one tail: its other
children hang free); other bones get a tenth of the diagonal.
"""

import contextlib

import bpy
from mathutils import Matrix

# Blender's enum value for keyframe_points.foreach_set("interpolation", …)
_LINEAR = 1


def rest_matrix(inverse_bind):
    """inv(IBM) with its scale removed (Blender bones have none)."""
    loc, rot, _ = inverse_bind.inverted_safe().decompose()
    return Matrix.Translation(loc) @ rot.to_matrix().to_4x4()


def fcurve(action, owner, path, index, group):
    """An F-curve of `action` for `owner`; Blender 4.4+ keeps F-curves in action slots."""
    if hasattr(action, "fcurve_ensure_for_datablock"):
        try:
            return action.fcurve_ensure_for_datablock(owner, path, index=index, group_name=group)
        except TypeError:  # 4.4 and 4.5 take no group name
            return action.fcurve_ensure_for_datablock(owner, path, index=index)
    return action.fcurves.new(path, index=index, action_group=group)


def keys(curve, frames, values):
    """Linear keys of `values` at `frames` on F-curve `curve`."""
    points = curve.keyframe_points
    points.add(len(frames))
    flat = [x for pair in zip(frames, values) for x in pair]
    points.foreach_set("co", flat)
    points.foreach_set("interpolation", [_LINEAR] * len(frames))
    curve.update()


def bone_keys(skinned, j, rest_j, p=None, rest_p=None):
    """Pose-bone keys of joint `j` at every key time of `skinned`, from its rest `rest_j` and its
    parent's (`p`, `rest_p`; none for a root): L = (R_p⁻¹ R_j)⁻¹ P_p⁻¹ P_j, P = S R (L = R_j⁻¹ P_j
    for a root), as lists of locations, rotations (each the nearer of ±q to the one before, so
    that keys interpolate the short way) and scales."""
    offset_inv = (rest_p.inverted() @ rest_j).inverted() if p is not None else rest_j.inverted()
    locs, rots, scales = [], [], []
    for k in range(len(skinned.times)):
        posed = skinned.skin_matrix(k, j) @ rest_j
        if p is not None:
            posed = (skinned.skin_matrix(k, p) @ rest_p).inverted() @ posed
        loc, rot, scale = (offset_inv @ posed).decompose()
        if rots and rots[-1].dot(rot) < 0:
            rot.negate()
        locs.append(loc)
        rots.append(rot)
        scales.append(scale)
    return locs, rots, scales


def key_bone(action, arm, name, frames, locs, rots, scales):
    """Linear location and rotation keys of pose bone `name` at `frames` in `action`, and scale
    keys where a scale is not 1."""
    base = f'pose.bones["{bpy.utils.escape_identifier(name)}"]'
    for c in range(3):
        keys(fcurve(action, arm, base + ".location", c, name), frames, [v[c] for v in locs])
    for c in range(4):
        keys(fcurve(action, arm, base + ".rotation_quaternion", c, name), frames, [q[c] for q in rots])
    if any(abs(s[c] - 1.0) > 1e-6 for s in scales for c in range(3)):
        for c in range(3):
            keys(fcurve(action, arm, base + ".scale", c, name), frames, [s[c] for s in scales])


@contextlib.contextmanager
def edit_mode(context, armature_object):
    """Edit mode on `armature_object` (made active and shown meanwhile), yielding its edit
    bones; then Object mode again, the active object and the visibility as they were."""
    view_layer = context.view_layer
    previous = view_layer.objects.active
    hidden = armature_object.hide_get()
    armature_object.hide_set(False)
    view_layer.objects.active = armature_object
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        yield armature_object.data.edit_bones
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
        view_layer.objects.active = previous
        armature_object.hide_set(hidden)


def _edit_bones(context, armature_object, skinned, bone_length):
    """Creates the bones in edit mode; returns their names, joint by joint. `bone_length` is
    that of a bone whose tail meets no child."""
    with edit_mode(context, armature_object) as bones:
        rests = [rest_matrix(ibm) for ibm in skinned.inverse_bind]
        parents = skinned.joint_parents
        lengths = [bone_length] * len(rests)
        children = [[] for _ in rests]  # in index order
        for c, p in enumerate(parents):
            if p >= 0:
                children[p].append(c)
        child_of = {}  # the first child of a joint that sits on its +Y axis: it is connected
        for j, rest in enumerate(rests):
            for c in children[j]:
                offset = rest.inverted() @ rests[c].translation
                if offset.y > 1e-6 * bone_length and offset.xz.length <= 1e-4 * offset.y:
                    lengths[j] = offset.y
                    child_of[j] = c
                    break
        edit = []
        for name, rest, length in zip(skinned.joint_names, rests, lengths):
            bone = bones.new(name)
            bone.head = (0.0, 0.0, 0.0)
            bone.tail = (0.0, length, 0.0)
            bone.matrix = rest
            edit.append(bone)
        for j, parent in enumerate(parents):
            if parent >= 0:
                edit[j].parent = edit[parent]
                edit[j].use_connect = child_of.get(parent) == j
        names = [b.name for b in edit]
    return names


def build(context, source, mesh, skinned, frame_of, name):
    """The rig for `skinned` (a glb.SkinnedMesh) on `mesh` (a new mesh datablock holding the
    rest pose), placed where `source` is. `frame_of(t)` maps a key time to a scene frame.
    Returns (armature object, mesh object, action); on failure removes what it created."""
    created = []
    try:
        collection = source.users_collection[0] if source.users_collection else context.scene.collection
        arm_data = bpy.data.armatures.new(f"{name}_rig")
        created.append(arm_data)
        arm = bpy.data.objects.new(f"{name}_rig", arm_data)
        created.append(arm)
        collection.objects.link(arm)
        arm.matrix_world = source.matrix_world.copy()
        arm.show_in_front = True

        obj = bpy.data.objects.new(f"{name}_skinned", mesh)
        created.append(obj)
        collection.objects.link(obj)
        obj.parent = arm
        obj.matrix_parent_inverse = Matrix.Identity(4)
        obj.matrix_basis = Matrix.Identity(4)
        if mesh.shape_keys:
            obj.shape_key_clear()
        obj.vertex_groups.clear()  # the source's own groups (names are kept on the mesh)

        xs = [p[c] for p in skinned.rest for c in range(3)]
        lo = [min(xs[c::3]) for c in range(3)]
        hi = [max(xs[c::3]) for c in range(3)]
        diag = sum((h - l) ** 2 for h, l in zip(hi, lo)) ** 0.5 or 1.0
        names = _edit_bones(context, arm, skinned, 0.1 * diag)

        groups = [obj.vertex_groups.new(name=n) for n in names]
        for i, influences in enumerate(skinned.influences):
            for j, w in influences:
                groups[j].add([i], w, "REPLACE")
        modifier = obj.modifiers.new("skinfit", "ARMATURE")
        modifier.object = arm

        action = bpy.data.actions.new(f"{name}_skinfit")
        created.append(action)
        arm.animation_data_create()
        arm.animation_data.action = action
        rest = [arm_data.bones[n].matrix_local.copy() for n in names]
        frames = [frame_of(t) for t in skinned.times]
        for j, p in enumerate(skinned.joint_parents):
            parent = (p, rest[p]) if p >= 0 else ()
            key_bone(action, arm, names[j], frames, *bone_keys(skinned, j, rest[j], *parent))
        return arm, obj, action
    except BaseException:
        stores = (
            (bpy.types.Object, bpy.data.objects),
            (bpy.types.Armature, bpy.data.armatures),
            (bpy.types.Action, bpy.data.actions),
        )
        for block in reversed(created):
            next(store for kind, store in stores if isinstance(block, kind)).remove(block)
        raise
