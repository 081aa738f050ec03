"""Keep Armature: the motion a skinned mesh makes before its Armature modifier (shape keys,
their drivers) becomes a few new bones on the armature the mesh already has, with
`skinfit compress --keep-skeleton`.

Spaces: A is the armature object's local space (bones' `matrix_local` R_j and pose matrices
P_j live there); M = A_world⁻¹ · mesh_world maps the mesh's local space into it and must be the
same at every frame (then Blender's Armature modifier moves a local vertex v to
M⁻¹ Σ_j ŵ_j P_j R_j⁻¹ M v, ŵ the deform groups divided by their sum).

What `write_input` writes, all in A (a glTF skin plays v' = Σ_j w_j G_j IBM_j v):
- one node per bone, children as in the armature; its local matrix at frame p is
  P_parent⁻¹ P_j (a root's is P_j), keyed as T/R/S at every frame, so G_j = P_j;
- the skin: the bones, IBM_j = R_j⁻¹; and one extra root joint that never moves, for vertices
  with no deform weight (they stay where they are, as in Blender);
- the mesh: POSITION = M · basis, JOINTS_n/WEIGHTS_n = ŵ, one morph target per frame whose
  mesh before the Armature modifier differs from the basis, M₃ (v_p − basis) (sparse: the moved
  vertices), weighted 1 at its frame and 0 elsewhere.

What `apply` does with skinfit's file: each added joint c (a child of bone π) becomes a bone
with rest R_c = IBM_c⁻¹ and keys L_c = (R_π⁻¹ R_c)⁻¹ P_π⁻¹ P_c, P = S·R with the file's skinning
matrices S = G·IBM, in the armature's action (the bones it had keep theirs); a copy of the mesh
without shape keys gets the file's weights on the vertices the morphs moved (the others keep
their groups exactly) and the original is hidden. A mesh that rode on a bone becomes a skinned
mesh on the armature at M, its unmoved vertices wholly on that bone.
"""

import struct
from array import array

import bpy
from mathutils import Matrix, Vector

from .export import ExportError
from .rig import bone_keys, edit_mode, key_bone, rest_matrix

# glTF component types and buffer targets
_FLOAT, _USHORT, _UINT = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
# the joint of the vertices no bone deforms
STATIC_JOINT = "skinfit_unskinned"


class Binding:
    """How a mesh hangs on its armature `arm`: deformed by its Armature `modifier`, or riding
    rigidly on `bone` (its parent, or an ancestor's, is that bone; glTF importers make such
    meshes of morph meshes below a joint) as if all its vertices were on that bone alone."""

    def __init__(self, arm, modifier=None, bone=None):
        self.arm, self.modifier, self.bone = arm, modifier, bone


def armature_of(obj):
    """`obj`'s Binding; ExportError when it is neither a plain skinned mesh (one Armature
    modifier on vertex groups, nothing else enabled) nor a mesh without modifiers below a bone."""
    mods = [m for m in obj.modifiers if m.show_viewport]
    arms = [m for m in mods if m.type == "ARMATURE"]
    others = [m.name for m in mods if m.type != "ARMATURE"] + [m.name for m in arms[1:]]
    if others:
        raise ExportError(
            f"'{obj.name}' has modifiers besides an Armature modifier ({', '.join(others)}): "
            "Keep Armature converts shape keys on a mesh with one Armature modifier only"
        )
    if arms:
        mod = arms[0]
        if mod.object is None:
            raise ExportError(f"'{obj.name}': its Armature modifier has no armature")
        if mod.use_deform_preserve_volume or mod.use_bone_envelopes or not mod.use_vertex_groups:
            raise ExportError(
                f"'{obj.name}': its Armature modifier must deform by vertex groups only "
                "(no Preserve Volume, no Bone Envelopes): glTF skins are linear blends"
            )
        return Binding(mod.object, modifier=mod)
    child = obj
    while child.parent is not None:
        if child.parent_type == "BONE" and child.parent.type == "ARMATURE" and child.parent_bone:
            return Binding(child.parent, bone=child.parent_bone)
        if child.parent_type != "OBJECT":
            break
        child = child.parent
    raise ExportError(
        f"'{obj.name}' has no Armature modifier and hangs on no bone: Keep Armature needs the "
        "armature the mesh already has"
    )


class Written:
    """What `write_input` wrote: the bones (joint j = `bones[j]`), the extra static joint's
    index (or None), the vertices the morphs move, the frames' times and M."""

    def __init__(self, bones, static, moved, times, matrix):
        self.bones = bones
        self.static = static
        self.moved = moved
        self.times = times
        self.matrix = matrix


def _mesh_to_armature(binding, arm, obj):
    """M at this frame (`arm`, `obj` evaluated): A⁻¹ · mesh_world, or for a mesh riding on bone
    b, R_b P_b⁻¹ A⁻¹ · mesh_world (the mesh where it sits at the rest pose)."""
    m = arm.matrix_world.inverted() @ obj.matrix_world
    if binding.bone is None:
        return m
    bone = arm.pose.bones[binding.bone]
    return bone.bone.matrix_local @ bone.matrix.inverted() @ m


def _deform_weights(obj, arm):
    """Per vertex, [(joint, ŵ)] over the deform bones (ŵ normalised, as the modifier does)."""
    joint_of = {b.name: j for j, b in enumerate(arm.data.bones) if b.use_deform}
    group_joint = {g.index: joint_of[g.name] for g in obj.vertex_groups if g.name in joint_of}
    out = []
    for v in obj.data.vertices:
        pairs = [(group_joint[g.group], g.weight) for g in v.groups if g.group in group_joint and g.weight > 0]
        total = sum(w for _, w in pairs)
        # the Armature modifier leaves a vertex whose weights sum to 1e-4 or less where it is
        out.append([(j, w / total) for j, w in pairs] if total > 1e-4 else [])
    return out


def write_input(context, obj, frames, fps, path):
    """Writes the glTF described in the module doc for `frames`; returns a `Written`."""
    binding = armature_of(obj)
    arm, mod = binding.arm, binding.modifier
    scene = context.scene
    bones = list(arm.data.bones)
    index = {b.name: j for j, b in enumerate(bones)}
    n = len(obj.data.vertices)
    if n == 0:
        raise ExportError(f"'{obj.name}' has no vertices")
    basis = array("f", bytes(12 * n))
    obj.data.vertices.foreach_get("co", basis)
    m = None
    poses, shapes = [], []
    current = scene.frame_current, scene.frame_subframe
    if mod is not None:
        mod.show_viewport = False  # the mesh before the Armature modifier
    try:
        for f in frames:
            scene.frame_set(f)
            deps = context.evaluated_depsgraph_get()
            ev_arm, ev_obj = arm.evaluated_get(deps), obj.evaluated_get(deps)
            mf = _mesh_to_armature(binding, ev_arm, ev_obj)
            if m is None:
                m = mf
            elif max(abs(a - b) for ra, rb in zip(m, mf) for a, b in zip(ra, rb)) > 1e-5:
                raise ExportError(
                    f"'{obj.name}' moves against its armature '{arm.name}' at frame {f}: "
                    "Keep Armature needs the mesh fixed in the armature's space"
                )
            poses.append([ev_arm.pose.bones[b.name].matrix.copy() for b in bones])
            mesh = ev_obj.to_mesh()
            try:
                if len(mesh.vertices) != n:
                    raise ExportError(f"'{obj.name}' changes its vertex count at frame {f}")
                co = array("f", bytes(12 * n))
                mesh.vertices.foreach_get("co", co)
                shapes.append(co)
            finally:
                ev_obj.to_mesh_clear()
    finally:
        if mod is not None:
            mod.show_viewport = True
        scene.frame_set(current[0], subframe=current[1])

    m3 = m.to_3x3()
    rest = [m @ Vector(basis[3 * i : 3 * i + 3]) for i in range(n)]
    # (a frame equal to the basis, compared whole, is skipped)
    moved = sorted({k // 3 for shape in shapes if shape != basis for k in range(3 * n) if shape[k] != basis[k]})
    # per frame, M₃ (v_p − basis) of the moved vertices
    deltas = [
        [m3 @ Vector([shape[3 * i + c] - basis[3 * i + c] for c in range(3)]) for i in moved] for shape in shapes
    ]
    if not moved:
        raise ExportError(
            f"'{obj.name}' does not move before its Armature modifier over frames "
            f"{frames[0]}–{frames[-1]}: there are no shape-key motions to turn into bones"
        )
    if binding.bone is None:
        influences = _deform_weights(obj, arm)
    else:
        influences = [[(index[binding.bone], 1.0)]] * n
    unweighted = [i for i in moved if not influences[i]]
    if unweighted:
        raise ExportError(
            f"'{obj.name}': vertex {unweighted[0]} (and {len(unweighted) - 1} more) moves with the "
            "shape keys but has no weight on a deform bone: weight it, or convert without Keep Armature"
        )
    static = len(bones) if any(not inf for inf in influences) else None
    if static is not None:
        influences = [inf or [(static, 1.0)] for inf in influences]
    times = [(f - frames[0]) / fps for f in frames]

    g = _Gltf()
    nodes = []
    for b in bones:
        node = {"name": b.name}
        children = [index[c.name] for c in b.children]
        if children:
            node["children"] = children
        nodes.append(node)
    joints = list(range(len(bones)))
    ibms = [b.matrix_local.inverted() for b in bones]
    if static is not None:
        nodes.append({"name": STATIC_JOINT})
        joints.append(static)
        ibms.append(Matrix.Identity(4))
    mesh_node = len(nodes)
    roots = [j for j, b in enumerate(bones) if b.parent is None]
    roots += [static] if static is not None else []
    nodes.append({"name": obj.name, "mesh": 0, "skin": 0})

    prim = {"attributes": {}, "mode": 4}
    prim["attributes"]["POSITION"] = g.floats([x for v in rest for x in v], "VEC3", _ARRAY_BUFFER, bounds=True)
    obj.data.calc_loop_triangles()
    tris = [i for t in obj.data.loop_triangles for i in t.vertices]
    if tris:
        prim["indices"] = g.accessor(array("I", tris).tobytes(), _UINT, "SCALAR", len(tris), _ELEMENT_ARRAY_BUFFER)
    else:
        prim["mode"] = 0  # points
    most = max(len(inf) for inf in influences)
    largest_first = [sorted(inf, key=lambda p: -p[1]) for inf in influences]
    for s in range((most + 3) // 4):
        js, ws = array("H"), array("f")
        for inf in largest_first:
            slot = inf[4 * s : 4 * s + 4]
            slot += [(0, 0.0)] * (4 - len(slot))
            js.extend(j for j, _ in slot)
            ws.extend(w for _, w in slot)
        prim["attributes"][f"JOINTS_{s}"] = g.accessor(js.tobytes(), _USHORT, "VEC4", len(influences), _ARRAY_BUFFER)
        prim["attributes"][f"WEIGHTS_{s}"] = g.floats(ws, "VEC4", _ARRAY_BUFFER)
    # one sparse morph target per frame that moves anything
    targets, keyed = [], []
    for k, d in enumerate(deltas):
        if all(x.length_squared == 0.0 for x in d):
            continue
        keyed.append(k)
        targets.append({"POSITION": g.sparse(n, moved, [c for x in d for c in x])})
    prim["targets"] = targets
    g.json["meshes"] = [{"name": obj.data.name, "primitives": [prim], "weights": [0.0] * len(targets)}]
    ibm = g.floats([x for mat in ibms for c in range(4) for x in mat.col[c]], "MAT4")
    g.json["skins"] = [{"joints": joints, "inverseBindMatrices": ibm}]

    # the clip: T/R/S of every bone at every frame, the one-hot morph weights
    channels, samplers = [], []
    t_acc = g.floats(times, "SCALAR", bounds=True)

    def channel(node, path, values, ty):
        samplers.append({"input": t_acc, "output": g.floats(values, ty), "interpolation": "LINEAR"})
        channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path}})

    for j, b in enumerate(bones):
        p = index[b.parent.name] if b.parent else None
        ts, rs, ss = [], [], []
        last = None
        for pose in poses:
            local = pose[p].inverted() @ pose[j] if p is not None else pose[j]
            loc, rot, scale = local.decompose()
            if last is not None and last.dot(rot) < 0:
                rot.negate()
            last = rot
            ts.extend(loc)
            rs.extend((rot.x, rot.y, rot.z, rot.w))
            ss.extend(scale)
        channel(j, "translation", ts, "VEC3")
        channel(j, "rotation", rs, "VEC4")
        channel(j, "scale", ss, "VEC3")
    one_hot = []
    for k in range(len(frames)):
        one_hot.extend(1.0 if keyed[t] == k else 0.0 for t in range(len(keyed)))
    channel(mesh_node, "weights", one_hot, "SCALAR")
    g.json["animations"] = [{"name": "skinfit", "channels": channels, "samplers": samplers}]
    g.json["nodes"] = nodes
    g.json["scenes"] = [{"nodes": roots + [mesh_node]}]
    g.json["scene"] = 0
    g.write(path)
    return Written([b.name for b in bones], static, set(moved), times, m)


def apply(context, obj, skinned, written, frame_of):
    """Adds skinfit's new joints to `obj`'s armature and returns (armature, the converted copy
    of `obj`, the names of the new bones); see the module doc."""
    binding = armature_of(obj)
    arm = binding.arm
    first_new = len(written.bones) + (1 if written.static is not None else 0)
    if skinned.joint_names[: len(written.bones)] != written.bones or len(skinned.rest) != len(obj.data.vertices):
        raise ValueError("skinfit's file does not hold the armature and mesh that were written")
    added = range(first_new, len(skinned.joint_names))
    for c in added:
        if not 0 <= skinned.joint_parents[c] < len(written.bones):
            raise ValueError(f"skinfit's joint {skinned.joint_names[c]} does not hang under a bone")
    rests = {c: rest_matrix(skinned.inverse_bind[c]) for c in added}

    # the bones, in edit mode on the armature
    with edit_mode(context, arm) as edit:
        names = {}
        for c in added:
            parent = edit[written.bones[skinned.joint_parents[c]]]
            bone = edit.new(skinned.joint_names[c])
            bone.head = (0.0, 0.0, 0.0)
            bone.tail = (0.0, max(0.25 * parent.length, 1e-3), 0.0)
            bone.matrix = rests[c]
            bone.parent = parent
            bone.use_connect = False
            bone.use_deform = True
            names[c] = bone.name

    # their keys: L_c = (R_π⁻¹ R_c)⁻¹ P_π⁻¹ P_c
    if arm.animation_data is None:
        arm.animation_data_create()
    action = arm.animation_data.action
    if action is None:
        action = bpy.data.actions.new(f"{arm.name}Action")
        arm.animation_data.action = action
    frames = [frame_of(t) for t in skinned.times]
    for c in added:
        p = skinned.joint_parents[c]
        rest_p = arm.data.bones[written.bones[p]].matrix_local
        rest_c = arm.data.bones[names[c]].matrix_local
        key_bone(action, arm, names[c], frames, *bone_keys(skinned, c, rest_c, p, rest_p))

    # the mesh: a copy without shape keys, the moved vertices on the file's weights
    copy = obj.copy()
    copy.data = obj.data.copy()
    copy.name = f"{obj.name}_skinned"
    for collection in obj.users_collection or (context.scene.collection,):
        collection.objects.link(copy)
    if copy.data.shape_keys:
        copy.shape_key_clear()
    if binding.bone is not None:
        # a skinned mesh now: on the armature at M, every vertex on the bone it rode on
        copy.parent, copy.parent_type = arm, "OBJECT"
        copy.matrix_parent_inverse = Matrix.Identity(4)
        copy.matrix_basis = written.matrix
        copy.modifiers.new("Armature", "ARMATURE").object = arm
        rider = copy.vertex_groups.get(binding.bone) or copy.vertex_groups.new(name=binding.bone)
        rider.add(range(len(copy.data.vertices)), 1.0, "REPLACE")
    deform = {b.name for b in arm.data.bones if b.use_deform}
    bone_name = dict(enumerate(written.bones))
    bone_name.update(names)
    groups = {}

    def group(name):
        if name not in groups:
            groups[name] = copy.vertex_groups.get(name) or copy.vertex_groups.new(name=name)
        return groups[name]

    bone_groups = [g for g in copy.vertex_groups if g.name in deform]
    for i in sorted(written.moved):
        for g in bone_groups:
            g.remove([i])
        for j, w in skinned.influences[i]:
            if j not in bone_name:
                raise ValueError(f"skinfit put moved vertex {i} on joint {j}, which is not a bone")
            group(bone_name[j]).add([i], w, "REPLACE")
    return arm, copy, [names[c] for c in added]


class _Gltf:
    """A glTF document being written: its JSON and one binary buffer."""

    def __init__(self):
        self.json = {"asset": {"version": "2.0", "generator": "skinfit Blender add-on"}}
        self.bin = bytearray()

    def view(self, data, target=None):
        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        view = {"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)}
        if target is not None:
            view["target"] = target
        self.bin.extend(data)
        views = self.json.setdefault("bufferViews", [])
        views.append(view)
        return len(views) - 1

    def accessor(self, data, component, ty, count, target=None, extra=None):
        acc = {"bufferView": self.view(data, target), "componentType": component, "count": count, "type": ty}
        acc.update(extra or {})
        accessors = self.json.setdefault("accessors", [])
        accessors.append(acc)
        return len(accessors) - 1

    def floats(self, values, ty, target=None, bounds=False):
        width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[ty]
        data = array("f", values)
        extra = _bounds(data, width) if bounds else None
        return self.accessor(data.tobytes(), _FLOAT, ty, len(data) // width, target, extra)

    def sparse(self, count, indices, values):
        """A VEC3 float accessor of `count` zeros but at `indices` (with min/max, as morph
        targets' POSITION needs)."""
        data = array("f", values)
        lo, hi = _bounds(data, 3).values()
        if len(indices) < count:  # the zeros count too
            lo, hi = [min(x, 0.0) for x in lo], [max(x, 0.0) for x in hi]
        acc = {
            "componentType": _FLOAT,
            "count": count,
            "type": "VEC3",
            "min": lo,
            "max": hi,
            "sparse": {
                "count": len(indices),
                "indices": {"bufferView": self.view(array("I", indices).tobytes()), "componentType": _UINT},
                "values": {"bufferView": self.view(data.tobytes())},
            },
        }
        accessors = self.json.setdefault("accessors", [])
        accessors.append(acc)
        return len(accessors) - 1

    def write(self, path):
        import json

        self.bin.extend(b"\0" * (-len(self.bin) % 4))
        self.json["buffers"] = [{"byteLength": len(self.bin)}]
        text = json.dumps(self.json, separators=(",", ":")).encode("utf-8")
        text += b" " * (-len(text) % 4)
        with open(path, "wb") as f:
            f.write(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + 8 + len(self.bin)))
            f.write(struct.pack("<II", len(text), 0x4E4F534A) + text)
            f.write(struct.pack("<II", len(self.bin), 0x004E4942) + bytes(self.bin))


def _bounds(data, width):
    """min/max per component of f32 values (as stored)."""
    lo = [min(data[c::width]) for c in range(width)]
    hi = [max(data[c::width]) for c in range(width)]
    return {"min": lo, "max": hi}
