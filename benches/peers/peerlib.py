"""Shared pieces of the benchmarks: PC2 reading and writing, OBJ reading, LBS, and skinfit's
error metrics.

The metrics follow crates/skinfit-core/src/metrics.rs exactly. With V the reference's 3NP
coordinates (frames x vertices x xyz), V' the approximation's and D = V - V':
    erms         = 100 * ||D||_F / sqrt(3NP)
    disper       = 100 * ||D||_F / ||V - V_avg||_F, V_avg = each frame's vertex centroid
    max_avg_dist = (1/P) sum_p max_i ||v_i^p - v'_i^p||
    max          = max_{p,i} ||v_i^p - v'_i^p||
    rms          = ||D||_F / sqrt(3NP)
    erms_diag    = 1000 * rms / diag, diag = bounding-box diagonal of the rest pose (frame 0)
    erms_r       = 1000 * rms / (diag / 2) = 2 * erms_diag   (Le & Deng's published E_RMS)
"""

import struct

import numpy as np

_PC2_HEADER = struct.Struct("<12siiffi")
_PC2_MAGIC = b"POINTCACHE2\0"


def read_pc2(path):
    """Frames of a PC2 point cache as float32 (P, N, 3)."""
    with open(path, "rb") as f:
        head = f.read(_PC2_HEADER.size)
        if len(head) < _PC2_HEADER.size:
            raise SystemExit(f"{path}: too short for a PC2 header")
        magic, version, n, _start, _rate, p = _PC2_HEADER.unpack(head)
        if magic != _PC2_MAGIC or version != 1:
            raise SystemExit(f"{path}: not a version-1 PC2 file")
        data = np.fromfile(f, dtype="<f4", count=n * p * 3)
    if data.size != n * p * 3:
        raise SystemExit(f"{path}: {data.size} floats, the header promises {n * p * 3}")
    return data.reshape(p, n, 3)


def pc2_header(points, samples, start=0.0, rate=1.0):
    """The 32-byte header of a version-1 PC2 file of `samples` frames of `points` points."""
    return _PC2_HEADER.pack(_PC2_MAGIC, 1, points, start, rate, samples)


def write_pc2(path, frames):
    """Writes frames (P, N, 3) as a PC2 point cache of float32 (start frame 0, rate 1)."""
    data = np.ascontiguousarray(frames, dtype="<f4")
    with open(path, "wb") as f:
        f.write(pc2_header(data.shape[1], data.shape[0]))
        f.write(data.tobytes())


def read_obj_faces(path):
    """Polygons of an OBJ file as lists of 0-based vertex indices."""
    faces = []
    with open(path) as f:
        for line in f:
            if line.startswith("f "):
                faces.append([int(tok.split("/")[0]) - 1 for tok in line.split()[1:]])
    return faces


def bbox_diag(points):
    points = np.asarray(points, dtype=np.float64)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))


def lbs(rest, weights, transforms):
    """v'_i^p = sum_b w_ib (A_b^p v_i + t_b^p).

    rest (N, 3); weights (N, B) dense; transforms (P, B, 3, 4) rows [A | t] mapping rest to
    frame p. Returns (P, N, 3) float64.
    """
    rest_h = np.hstack([rest, np.ones((rest.shape[0], 1))])  # (N, 4)
    out = np.empty((transforms.shape[0], rest.shape[0], 3))
    for p, frame in enumerate(transforms):
        # blended 3x4 matrix of every vertex, applied to its homogeneous rest position
        blended = np.einsum("nb,bij->nij", weights, frame)
        out[p] = np.einsum("nij,nj->ni", blended, rest_h)
    return out


def metrics(reference, approx, diag):
    """skinfit's error figures of `approx` against `reference`, both (P, N, 3)."""
    ref = np.asarray(reference, dtype=np.float64)
    d = ref - np.asarray(approx, dtype=np.float64)
    p, n, _ = ref.shape
    total_sq = float(np.sum(d * d))
    spread_sq = float(np.sum((ref - ref.mean(axis=1, keepdims=True)) ** 2))
    dist = np.sqrt(np.sum(d * d, axis=2))
    rms = (total_sq / (3.0 * n * p)) ** 0.5
    return {
        "erms": 100.0 * rms,
        "disper": 100.0 * (total_sq / spread_sq) ** 0.5 if spread_sq > 0 else 0.0,
        "max_avg_dist": float(dist.max(axis=1).mean()),
        "max": float(dist.max()),
        "rms": rms,
        "erms_diag": 1000.0 * rms / diag,
        "diag": diag,
    }

