#!/usr/bin/env python3
"""Writes the small valid seed inputs of the fuzz targets into corpus/<target>/."""
import base64
import json
import os
import struct

HERE = os.path.dirname(os.path.abspath(__file__))


class Doc:
    """A glTF document under construction: JSON plus one binary buffer."""

    def __init__(self):
        self.json = {"asset": {"version": "2.0"}, "accessors": [], "bufferViews": [], "scene": 0,
                     "scenes": [{"nodes": [0]}]}
        self.bin = b""

    def floats(self, values, kind):
        comps = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}[kind]
        return self.accessor(struct.pack(f"<{len(values)}f", *values), 5126, kind, len(values) // comps)

    def ints(self, values, ctype, kind):
        fmt = {5121: "B", 5123: "H"}[ctype]
        comps = {"SCALAR": 1, "VEC4": 4}[kind]
        return self.accessor(struct.pack(f"<{len(values)}{fmt}", *values), ctype, kind, len(values) // comps)

    def accessor(self, data, ctype, kind, count):
        self.bin += b"\0" * (-len(self.bin) % 4)
        self.json["bufferViews"].append({"buffer": 0, "byteOffset": len(self.bin), "byteLength": len(data)})
        self.bin += data
        self.json["accessors"].append({"bufferView": len(self.json["bufferViews"]) - 1,
                                       "componentType": ctype, "type": kind, "count": count})
        return len(self.json["accessors"]) - 1

    def glb(self):
        self.bin += b"\0" * (-len(self.bin) % 4)
        j = dict(self.json, buffers=[{"byteLength": len(self.bin)}])
        js = json.dumps(j, separators=(",", ":")).encode()
        js += b" " * (-len(js) % 4)
        total = 12 + 8 + len(js) + 8 + len(self.bin)
        return (b"glTF" + struct.pack("<II", 2, total) + struct.pack("<I", len(js)) + b"JSON" + js
                + struct.pack("<I", len(self.bin)) + b"BIN\0" + self.bin)

    def data_uri_gltf(self):
        uri = "data:application/octet-stream;base64," + base64.b64encode(self.bin).decode()
        return json.dumps(dict(self.json, buffers=[{"byteLength": len(self.bin), "uri": uri}])).encode()


TRI = [0, 0, 0, 1, 0, 0, 0, 1, 0]


def morph(interp):
    """A triangle with two morph targets on node 1 (child of a translated node 0)."""
    d = Doc()
    pos = d.floats(TRI, "VEC3")
    t0 = d.floats([1, 0, 0] * 3, "VEC3")
    t1 = d.floats([0, 2, 0] * 3, "VEC3")
    idx = d.ints([0, 1, 2], 5123, "SCALAR")
    keys = d.floats([0, 1, 2], "SCALAR")
    vals = [[0, 0], [1, 0.5], [0, 1]]
    flat = [x for v in vals for x in ([1, 1] + v + [1, 1] if interp == "CUBICSPLINE" else v)]
    out = d.floats(flat, "SCALAR")
    d.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos}, "indices": idx,
                                         "targets": [{"POSITION": t0}, {"POSITION": t1}]}],
                         "weights": [0, 0]}]
    d.json["nodes"] = [{"children": [1], "translation": [0, 0, 5]}, {"mesh": 0, "name": "tri"}]
    d.json["animations"] = [{"name": "w", "samplers": [{"input": keys, "output": out, "interpolation": interp}],
                             "channels": [{"sampler": 0, "target": {"node": 1, "path": "weights"}}]}]
    return d


def skin():
    """A triangle skinned to two joints; joint 1 rotates and translates."""
    d = Doc()
    pos = d.floats(TRI, "VEC3")
    joints = d.ints([0, 1, 0, 0] * 3, 5121, "VEC4")
    weights = d.floats([1, 0, 0, 0, 0.5, 0.5, 0, 0, 0, 1, 0, 0], "VEC4")
    ibm = d.floats([1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1] * 2, "MAT4")
    keys = d.floats([0, 0.5, 1], "SCALAR")
    rot = d.floats([0, 0, 0, 1, 0, 0, 0.7071068, 0.7071068, 0, 0, 1, 0], "VEC4")
    tr = d.floats([0, 0, 0, 0, 1, 0, 1, 1, 0], "VEC3")
    d.json["meshes"] = [{"primitives": [{"attributes": {"POSITION": pos, "JOINTS_0": joints,
                                                        "WEIGHTS_0": weights}}]}]
    d.json["nodes"] = [{"children": [1, 2]}, {"mesh": 0, "skin": 0}, {"children": [3]}, {"translation": [0, 1, 0]}]
    d.json["skins"] = [{"joints": [2, 3], "inverseBindMatrices": ibm}]
    d.json["animations"] = [{"samplers": [{"input": keys, "output": rot}, {"input": keys, "output": tr, "interpolation": "STEP"}],
                             "channels": [{"sampler": 0, "target": {"node": 3, "path": "rotation"}},
                                          {"sampler": 1, "target": {"node": 2, "path": "translation"}}]}]
    return d


def pc2(frames):
    points = len(frames[0])
    head = b"POINTCACHE2\0" + struct.pack("<iiffi", 1, points, 0.0, 1.0, len(frames))
    return head + b"".join(struct.pack("<3f", *v) for f in frames for v in f)


def write(target, name, data):
    d = os.path.join(HERE, "corpus", target)
    os.makedirs(d, exist_ok=True)
    with open(os.path.join(d, name), "wb") as f:
        f.write(data)


write("gltf_read", "morph_linear.glb", morph("LINEAR").glb())
write("gltf_read", "morph_cubic.gltf", morph("CUBICSPLINE").data_uri_gltf())
write("gltf_read", "skin.glb", skin().glb())
tri = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
cache = pc2([tri, [(x, y + 1, z) for x, y, z in tri], [(x + 1, y, z) for x, y, z in tri]])
obj_a = b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1\n"
obj_b = b"v 0 1 0\nv 1 1 0\nv 0 2 0\nvt 0 0\nvt 1 0\nvt 0 1\nvn 0 0 1\nf 1/1/1 2/2/1 3/3/1\n"
write("point_cache", "tri.bin", struct.pack("<H", len(cache)) + cache + obj_a + b"\0" + obj_b)
