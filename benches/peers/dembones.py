#!/usr/bin/env python3
"""Runs Electronic Arts' Dem Bones (PyPI py-dem-bones) on a PC2 animation and prints JSON:
its solve time and its error, measured with skinfit's metric definitions (peerlib.metrics)
from its own weights and transforms.

usage: dembones.py ANIM.pc2 --mesh REST.obj -B BONES [-K 4] [--iters 30] [--threads 2]

Frame 0 is the rest pose (the OBJ holds frame 0 and the faces; Dem Bones needs the faces to
grow and split its bone clusters). Dem Bones solves rigid bones; the remaining settings are
the library's defaults.
"""

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peerlib import bbox_diag, lbs, metrics, read_obj_faces, read_pc2  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("anim")
    ap.add_argument("--mesh", required=True, help="rest mesh .obj (faces)")
    ap.add_argument("-B", "--bones", type=int, required=True)
    ap.add_argument("-K", "--max-influences", type=int, default=4)
    ap.add_argument("--iters", type=int, default=30, help="Dem Bones nIters")
    ap.add_argument("--threads", type=int, default=2, help="OpenMP threads")
    a = ap.parse_args()

    # OpenMP reads this when the native module loads
    os.environ["OMP_NUM_THREADS"] = str(a.threads)
    import py_dem_bones

    frames = read_pc2(a.anim)
    p, n, _ = frames.shape
    rest = frames[0].astype(np.float64)
    faces = read_obj_faces(a.mesh)
    if faces and max(max(f) for f in faces) >= n:
        raise SystemExit(f"{a.mesh}: faces index past the {n} vertices of {a.anim}")

    db = py_dem_bones.DemBones()
    db.nIters = a.iters
    db.nB = a.bones
    db.nnz = a.max_influences
    db.nV, db.nF, db.nS = n, p, 1
    db.fStart = np.array([0, p], dtype=np.int32)
    db.subjectID = np.zeros(p, dtype=np.int32)
    db.u = np.ascontiguousarray(rest.T)  # (3, N)
    # (3P, N): rows x, y, z of frame 0, then of frame 1, ...
    db.v = np.ascontiguousarray(frames.astype(np.float64).transpose(0, 2, 1).reshape(3 * p, n))
    db.fv = faces

    cpu0, t0 = time.process_time(), time.perf_counter()
    db.compute()
    seconds = time.perf_counter() - t0
    cpu = time.process_time() - cpu0

    bones = int(db.nB)  # Dem Bones may end with fewer bones than asked for
    weights = np.asarray(db.get_weights(), dtype=np.float64).T  # (N, B)
    # db.m is (4P, 4B): frame p, bone b at rows 4p.., columns 4b.., column-vector 4x4
    m = np.asarray(db.m, dtype=np.float64).reshape(p, 4, bones, 4).transpose(0, 2, 1, 3)
    approx = lbs(rest, weights, m[:, :, :3, :])
    err = metrics(frames, approx, bbox_diag(rest))
    print(json.dumps({
        "tool": f"Dem Bones {py_dem_bones.__dem_bones_version__} (py-dem-bones {py_dem_bones.__version__})",
        "input": a.anim, "vertices": n, "frames": p,
        "bones": bones, "bones_requested": a.bones, "max_influences": a.max_influences,
        "iterations": a.iters, "threads": a.threads,
        "seconds": seconds, "cpu_seconds": cpu,
        "max_influences_used": int((weights > 0).sum(axis=1).max()),
        # Dem Bones' own figure, sqrt(sum ||v - v'||^2 / NP) = sqrt(3) * rms: a check of lbs()
        "native_rmse": float(db.rmse()),
        "error": err,
    }, indent=1))


if __name__ == "__main__":
    main()
