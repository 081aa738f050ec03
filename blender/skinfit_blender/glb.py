"""Reads the skinned .glb that `skinfit compress` writes: rest positions, per-vertex
influences, the joints (with their hierarchy) and each joint's world matrix at every key time.

Only what a skin needs is read (no materials, no morph targets). The skinning matrix of joint j
at time t is, as the glTF spec defines it, S_j(t) = G_j(t) · IBM_j, with G_j the joint node's
world matrix (its ancestors' local TRS, animated or static, multiplied down the tree) and IBM_j
its inverse bind matrix; the skinned position is v' = Σ_j w_j S_j(t) v. The mesh node's own
transform does not enter (the spec ignores it for skinned meshes).

No numpy: Debian's Blender runs on the system Python, which may not have it.
"""

import json
import struct
from array import array

from mathutils import Matrix, Quaternion, Vector

_MAGIC = b"glTF"
_JSON_CHUNK = 0x4E4F534A
_BIN_CHUNK = 0x004E4942
# componentType → (struct code, size, divisor when normalized)
_COMPONENTS = {
    5120: ("b", 1, 127.0),
    5121: ("B", 1, 255.0),
    5122: ("h", 2, 32767.0),
    5123: ("H", 2, 65535.0),
    5125: ("I", 4, None),
    5126: ("f", 4, None),
}
_WIDTHS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT4": 16}


class GlbError(Exception):
    """The file is not the skinned glTF the add-on expects (message names the problem)."""


class Glb:
    """A binary glTF file: its JSON document and BIN chunk."""

    def __init__(self, data):
        if len(data) < 20 or data[:4] != _MAGIC:
            raise GlbError("not a binary glTF file")
        version, length = struct.unpack_from("<II", data, 4)
        if version != 2 or length > len(data):
            raise GlbError("unsupported glTF version or truncated file")
        self.json = None
        self.bin = b""
        offset = 12
        while offset + 8 <= length:
            size, kind = struct.unpack_from("<II", data, offset)
            body = data[offset + 8 : offset + 8 + size]
            if kind == _JSON_CHUNK:
                self.json = json.loads(body.decode("utf-8"))
            elif kind == _BIN_CHUNK:
                self.bin = body
            offset += 8 + size
        if self.json is None:
            raise GlbError("no JSON chunk")

    @classmethod
    def read(cls, path):
        with open(path, "rb") as f:
            return cls(f.read())

    def list(self, key):
        return self.json.get(key, [])

    def accessor(self, index):
        """The accessor's elements as a list of tuples (floats, normalised integers as floats)."""
        acc = self.list("accessors")[index]
        if "sparse" in acc:
            raise GlbError(f"accessor {index} is sparse")
        code, size, divisor = _COMPONENTS[acc["componentType"]]
        width = _WIDTHS[acc["type"]]
        count = acc["count"]
        if "bufferView" not in acc:
            return [(0.0,) * width] * count
        view = self.list("bufferViews")[acc["bufferView"]]
        if view.get("buffer", 0) != 0:
            raise GlbError(f"accessor {index} is not in the BIN chunk")
        start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
        stride = view.get("byteStride") or size * width
        if stride == size * width:
            flat = array(code)
            flat.frombytes(self.bin[start : start + count * stride])
            if len(flat) != count * width:
                raise GlbError(f"accessor {index} runs past the end of the buffer")
        else:
            flat = []
            for k in range(count):
                flat.extend(struct.unpack_from(f"<{width}{code}", self.bin, start + k * stride))
        if divisor is not None and acc.get("normalized", False):
            flat = [x / divisor for x in flat]
        return [tuple(flat[k * width : (k + 1) * width]) for k in range(count)]


def _node_matrix(node, translation=None, rotation=None, scale=None):
    """The node's local matrix, with animated T/R/S replacing its static ones where given."""
    if "matrix" in node and translation is None and rotation is None and scale is None:
        m = node["matrix"]  # column-major
        return Matrix([[m[c * 4 + r] for c in range(4)] for r in range(4)])
    t = translation if translation is not None else node.get("translation", (0.0, 0.0, 0.0))
    x, y, z, w = rotation if rotation is not None else node.get("rotation", (0.0, 0.0, 0.0, 1.0))
    s = scale if scale is not None else node.get("scale", (1.0, 1.0, 1.0))
    m = Quaternion((w, x, y, z)).normalized().to_matrix().to_4x4()
    for c in range(3):
        for r in range(3):
            m[r][c] *= s[c]
    m.translation = Vector(t)
    return m


def _sample(times, values, interpolation, t, rotation):
    """A sampler's value at time t (LINEAR: lerp, or nlerp for rotations; STEP; CUBICSPLINE
    evaluated as Hermite splines)."""
    cubic = interpolation == "CUBICSPLINE"

    def value(k):
        return values[3 * k + 1] if cubic else values[k]

    if t <= times[0]:
        return value(0)
    if t >= times[-1]:
        return value(len(times) - 1)
    lo, hi = 0, len(times) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if times[mid] <= t:
            lo = mid
        else:
            hi = mid
    dt = times[hi] - times[lo]
    u = (t - times[lo]) / dt if dt > 0 else 0.0
    a, b = value(lo), value(hi)
    if interpolation == "STEP" or u == 0.0:
        return a
    if cubic:
        out_tangent, in_tangent = values[3 * lo + 2], values[3 * hi]
        u2, u3 = u * u, u * u * u
        h = (2 * u3 - 3 * u2 + 1, dt * (u3 - 2 * u2 + u), -2 * u3 + 3 * u2, dt * (u3 - u2))
        out = tuple(
            h[0] * a[i] + h[1] * out_tangent[i] + h[2] * b[i] + h[3] * in_tangent[i] for i in range(len(a))
        )
    else:
        if rotation and sum(x * y for x, y in zip(a, b)) < 0:
            b = tuple(-x for x in b)
        out = tuple(x + u * (y - x) for x, y in zip(a, b))
    if rotation:
        norm = sum(x * x for x in out) ** 0.5 or 1.0
        out = tuple(x / norm for x in out)
    return out


def _local_at(node, n, channels, t):
    """Node n's local matrix at time t, its animated paths sampled from `channels`."""
    animated = {}
    for path in ("translation", "rotation", "scale"):
        if (n, path) in channels:
            times, values, interp = channels[(n, path)]
            animated[path] = _sample(times, values, interp, t, path == "rotation")
    return _node_matrix(node, **animated)


class SkinnedMesh:
    """The one skinned mesh of a skinfit output, ready to become a Blender armature.

    - `rest`: the rest positions (list of 3-tuples), vertex i = vertex i of the input;
    - `influences`: per vertex, a list of (joint, weight) with weight > 0;
    - `joint_names`, `joint_parents` (index of the nearest ancestor that is a joint, or -1);
    - `inverse_bind`: IBM_j as mathutils matrices;
    - `times`: the animation's key times (seconds, the union over its samplers);
    - `world`: `world[k][j]` = G_j at `times[k]`.
    """

    def __init__(self, glb):
        nodes = glb.list("nodes")
        holders = [i for i, n in enumerate(nodes) if "skin" in n and "mesh" in n]
        if len(holders) != 1:
            raise GlbError(f"expected one skinned mesh, found {len(holders)}")
        holder = nodes[holders[0]]
        primitives = glb.list("meshes")[holder["mesh"]]["primitives"]
        if len(primitives) != 1:
            raise GlbError(f"expected one primitive, found {len(primitives)}")
        attributes = primitives[0]["attributes"]
        self.rest = glb.accessor(attributes["POSITION"])
        self.influences = [[] for _ in self.rest]
        k = 0
        while f"JOINTS_{k}" in attributes:
            joints = glb.accessor(attributes[f"JOINTS_{k}"])
            weights = glb.accessor(attributes[f"WEIGHTS_{k}"])
            for i, (js, ws) in enumerate(zip(joints, weights)):
                self.influences[i].extend((int(j), w) for j, w in zip(js, ws) if w > 0.0)
            k += 1
        skin = glb.list("skins")[holder["skin"]]
        joint_nodes = skin["joints"]
        if "inverseBindMatrices" in skin:
            self.inverse_bind = [
                Matrix([[m[c * 4 + r] for c in range(4)] for r in range(4)])
                for m in glb.accessor(skin["inverseBindMatrices"])
            ]
        else:
            self.inverse_bind = [Matrix.Identity(4) for _ in joint_nodes]
        parent = {}
        for i, n in enumerate(nodes):
            for c in n.get("children", []):
                parent[c] = i
        joint_of = {n: j for j, n in enumerate(joint_nodes)}
        self.joint_names = [nodes[n].get("name", f"joint{j}") for j, n in enumerate(joint_nodes)]
        self.joint_parents = []
        for n in joint_nodes:
            p = parent.get(n)
            while p is not None and p not in joint_of:
                p = parent.get(p)
            self.joint_parents.append(joint_of[p] if p is not None else -1)

        # the first animation's channels on nodes, by node and path
        channels = {}
        animations = glb.list("animations")
        if animations:
            anim = animations[0]
            for ch in anim["channels"]:
                target = ch["target"]
                if "node" not in target or target["path"] not in ("translation", "rotation", "scale"):
                    continue
                s = anim["samplers"][ch["sampler"]]
                times = [t[0] for t in glb.accessor(s["input"])]
                values = glb.accessor(s["output"])
                channels[(target["node"], target["path"])] = (
                    times,
                    values,
                    s.get("interpolation", "LINEAR"),
                )
        self.times = sorted({t for times, _, _ in channels.values() for t in times}) or [0.0]

        # G_j at every key time: the local matrices of the joint's ancestors, root first
        chains = []
        for n in joint_nodes:
            chain = [n]
            while chain[-1] in parent:
                chain.append(parent[chain[-1]])
            chains.append(chain[::-1])
        self.world = []
        for t in self.times:
            local = {}
            frame = []
            for chain in chains:
                g = Matrix.Identity(4)
                for n in chain:
                    if n not in local:
                        local[n] = _local_at(nodes[n], n, channels, t)
                    g = g @ local[n]
                frame.append(g)
            self.world.append(frame)

    def skin_matrix(self, k, j):
        """S_j at `times[k]`: G_j · IBM_j."""
        return self.world[k][j] @ self.inverse_bind[j]
