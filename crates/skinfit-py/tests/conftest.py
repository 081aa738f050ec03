"""Shared helpers of the skinfit Python tests: data (../shared's when present) and the CLI."""

import os
import pathlib
import shutil
import struct

import numpy as np
import pytest

ROOT = pathlib.Path(__file__).resolve().parents[3]
# the data sets: ../shared/data beside the checkout (or $SKINFIT_DATA, as for the benchmarks)
SHARED = pathlib.Path(os.environ.get("SKINFIT_DATA", ROOT.parent / "shared" / "data"))


def read_pc2(path):
    """(P, N, 3) float32 frames of a PC2 point cache, read with numpy."""
    with open(path, "rb") as f:
        magic, _version, n, _start, _rate, p = struct.unpack("<12siiffi", f.read(32))
        assert magic == b"POINTCACHE2\0", path
        return np.fromfile(f, dtype="<f4", count=p * n * 3).reshape(p, n, 3)


def write_pc2(path, frames):
    frames = np.ascontiguousarray(frames, dtype="<f4")
    p, n, _ = frames.shape
    with open(path, "wb") as f:
        f.write(struct.pack("<12siiffi", b"POINTCACHE2\0", 1, n, 0.0, 1.0, p))
        f.write(frames.tobytes())


def write_obj(path, verts, faces):
    with open(path, "w") as f:
        for v in verts:
            f.write(f"v {v[0]:.9g} {v[1]:.9g} {v[2]:.9g}\n")
        for t in faces:
            f.write(f"f {t[0] + 1} {t[1] + 1} {t[2] + 1}\n")


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def strip_lbs(n_per_bone=150, bones=4, frames=24, seed=1):
    """An exact LBS animation: a strip of vertices along x over `bones` rigid parts, each
    vertex blended between its part and the next near their border (K = 2). Returns rest
    (N, 3), frames (P, N, 3) float64, weights (N, B) dense, transforms (P, B, 3, 4),
    triangles (T, 3)."""
    rng = np.random.default_rng(seed)
    cols = bones * n_per_bone // 3
    xs = np.linspace(0.0, bones, cols)
    grid = np.array([[x, y, z] for x in xs for y, z in ((0, 0), (0.3, 0), (0.15, 0.25))])
    n = len(grid)
    w = np.zeros((n, bones))
    for i, (x, _, _) in enumerate(grid):
        b = min(int(x), bones - 1)
        t = x - b
        if t > 0.8 and b + 1 < bones:
            s = (t - 0.8) / 0.4
            w[i, b], w[i, b + 1] = 1 - s, s
        elif t < 0.2 and b > 0:
            s = (0.2 - t) / 0.4
            w[i, b], w[i, b - 1] = 1 - s, s
        else:
            w[i, b] = 1.0
    T = np.zeros((frames, bones, 3, 4))
    for p in range(frames):
        for b in range(bones):
            R = rotation(rng.normal(size=3), 0.6 * rng.uniform(-1, 1))
            T[p, b, :, :3] = R
            T[p, b, :, 3] = rng.normal(scale=0.3, size=3)
    homog = np.concatenate([grid, np.ones((n, 1))], axis=1)
    posed = np.einsum("pbij,nj->pbni", T, homog)
    out = np.einsum("nb,pbni->pni", w, posed)
    faces = []
    for c in range(cols - 1):
        a, b2 = 3 * c, 3 * (c + 1)
        for k in range(3):
            faces.append([a + k, a + (k + 1) % 3, b2 + k])
            faces.append([a + (k + 1) % 3, b2 + (k + 1) % 3, b2 + k])
    return grid, out, w, T, np.array(faces)


def skinfit_bin():
    """The `skinfit` binary (SKINFIT_BIN, or the checkout's release build), or None."""
    env = os.environ.get("SKINFIT_BIN")
    if env:
        return env
    built = ROOT / "target" / "release" / "skinfit"
    if built.exists():
        return str(built)
    return shutil.which("skinfit")


@pytest.fixture
def cli():
    path = skinfit_bin()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail("no skinfit binary: set SKINFIT_BIN (CI builds it first)")
        pytest.skip("no skinfit binary (set SKINFIT_BIN or cargo build --release)")
    return path
