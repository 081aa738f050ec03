#!/usr/bin/env python3
"""The animation of ../shared/tools/make_lbs_anim.py, streamed: for inputs too big for it.

make_lbs_anim.py holds the whole animation in float64 twice (and its self-check a third
time); at 10^8 vertex-frames that is 7 GB and an hour on this machine. This script calls the
same functions in the same order with the same seed (so the skeleton, mesh, weights and motion
are the same), evaluates LBS one frame at a time with each vertex's K weights, and writes
PREFIX.pc2 and PREFIX.obj as it goes (no .npz, no self-check).

usage: lbs_anim_stream.py TOOLS_DIR --out PREFIX -N N -P P -B B -K K [--seed S]
"""

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers"))
from peerlib import pc2_header  # noqa: E402


def main():
    tools = sys.argv[1]
    sys.path.insert(0, tools)
    import make_lbs_anim as mk  # noqa: E402

    ap = argparse.ArgumentParser()
    ap.add_argument("--out", required=True)
    ap.add_argument("-N", type=int, default=5000)
    ap.add_argument("-P", type=int, default=100)
    ap.add_argument("-B", type=int, default=20)
    ap.add_argument("-K", type=int, default=4)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args(sys.argv[2:])
    # make_lbs_anim.py's defaults: tree, amp 35°, root move 0.5, sigma 0.25, radius 0.3, 30 fps
    rng = np.random.default_rng(a.seed)
    heads, tails, parents = mk.make_skeleton(a.B, "tree", rng)
    limbs = mk.limbs_of(parents)
    verts, faces = mk.make_tube_mesh(heads, tails, limbs, a.N, 0.3)
    _, idx, vals = mk.make_weights(verts, heads, tails, a.K, 0.25)
    M, _, _ = mk.animate(heads, parents, a.P, rng, 35.0, 30.0, 0.5)
    n = verts.shape[0]
    os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
    with open(a.out + ".pc2", "wb") as f:
        f.write(pc2_header(n, a.P))
        for p in range(a.P):
            # v = Σ_k w_k (R_{b_k} v + t_{b_k}) over each vertex's K influences
            R, t = M[p, idx, :3, :3], M[p, idx, :3, 3]  # (N, K, 3, 3), (N, K, 3)
            v = np.einsum("nk,nkij,nj->ni", vals, R, verts) + np.einsum("nk,nki->ni", vals, t)
            f.write(np.ascontiguousarray(v, dtype="<f4").tobytes())
    mk.write_obj(a.out + ".obj", verts, faces)
    print(f"{a.out}: {n} vertices × {a.P} frames, B = {a.B}, K = {a.K}")


if __name__ == "__main__":
    main()
