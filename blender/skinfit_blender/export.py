"""The evaluated mesh of every frame as skinfit's input: a PC2 point cache and a rest OBJ.

Positions are written in the object's local space and Blender's axes, untouched, in Blender's
vertex order. The OBJ carries positions and faces only (no UVs or normals), so skinfit keeps
one glTF vertex per Blender vertex and vertex i of its output is vertex i here.
"""

import struct
from array import array


class ExportError(Exception):
    """The animation cannot be written for skinfit (message names the problem)."""


def evaluated_positions(depsgraph, obj):
    """The flat xyz positions of `obj`'s evaluated mesh (shape keys, modifiers, caches)."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        co = array("f", bytes(4 * 3 * len(mesh.vertices)))
        mesh.vertices.foreach_get("co", co)
    finally:
        evaluated.to_mesh_clear()
    return co


def evaluated_faces(depsgraph, obj):
    """The polygons of `obj`'s evaluated mesh as tuples of vertex indices."""
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        faces = [tuple(p.vertices) for p in mesh.polygons]
    finally:
        evaluated.to_mesh_clear()
    return faces


def sample_frames(context, obj, frames, progress=None):
    """Positions of `obj` at each frame (in order), and the faces at the first one. The scene
    is left at the frame it was on. Raises ExportError when the vertex count changes."""
    scene = context.scene
    current = scene.frame_current, scene.frame_subframe
    out = []
    faces = None
    try:
        for k, frame in enumerate(frames):
            scene.frame_set(frame)
            depsgraph = context.evaluated_depsgraph_get()
            co = evaluated_positions(depsgraph, obj)
            if faces is None:
                faces = evaluated_faces(depsgraph, obj)
            elif len(co) != len(out[0]):
                raise ExportError(
                    f"'{obj.name}' has {len(out[0]) // 3} vertices at frame {frames[0]} but "
                    f"{len(co) // 3} at frame {frame}: skinning needs a fixed vertex count "
                    "(a modifier changes the topology)"
                )
            out.append(co)
            if progress:
                progress(k + 1, len(frames))
    finally:
        scene.frame_set(current[0], subframe=current[1])
    if not out or not out[0]:
        raise ExportError(f"'{obj.name}' has no vertices")
    return out, faces


def write_pc2(path, frames, start_frame, step=1.0):
    """PC2: `POINTCACHE2\\0`, version 1, points, start frame, frame step, samples, xyz f32."""
    points = len(frames[0]) // 3
    with open(path, "wb") as f:
        f.write(struct.pack("<12siiffi", b"POINTCACHE2\0", 1, points, start_frame, step, len(frames)))
        f.writelines(
            array("f", co).tobytes() for co in frames
        )  # native order: little endian on Blender's platforms


def write_obj(path, positions, faces):
    """An OBJ of the positions (flat xyz) and faces (0-based vertex tuples)."""
    lines = ["# written by the skinfit Blender add-on: positions and faces only\n"]
    lines.extend(
        f"v {positions[i]:.9g} {positions[i + 1]:.9g} {positions[i + 2]:.9g}\n"
        for i in range(0, len(positions), 3)
    )
    lines.extend("f " + " ".join(str(v + 1) for v in face) + "\n" for face in faces)
    with open(path, "w", encoding="ascii") as f:
        f.writelines(lines)
