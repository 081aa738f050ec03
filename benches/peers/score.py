#!/usr/bin/env python3
"""Error of a played-back animation against its input, with skinfit's metrics, as JSON.

usage: score.py INPUT.pc2 PLAYED.pc2

PLAYED.pc2 is what a viewer shows of skinfit's output (tests/e2e/play.mjs). diag is the
bounding-box diagonal of the input's frame 0. When the viewer shows another number of
vertices than the input has (a writer may split vertices), each shown vertex is paired with
the input vertex nearest to it in frame 0, and every copy counts.
"""

import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from peerlib import bbox_diag, metrics, read_pc2  # noqa: E402


def nearest(ref0, shown0):
    """Index into ref0 of the point nearest to each row of shown0 (brute force, in blocks)."""
    ref0 = ref0.astype(np.float64)
    out = []
    for block in np.array_split(shown0.astype(np.float64), max(1, len(shown0) // 1024)):
        d2 = ((block[:, None, :] - ref0[None, :, :]) ** 2).sum(axis=2)
        out.append(d2.argmin(axis=1))
    return np.concatenate(out)


def main():
    if len(sys.argv) != 3:
        raise SystemExit(__doc__)
    ref, shown = read_pc2(sys.argv[1]), read_pc2(sys.argv[2])
    if ref.shape[0] != shown.shape[0]:
        raise SystemExit(f"{sys.argv[2]}: {shown.shape[0]} frames, the input has {ref.shape[0]}")
    rows = slice(None)
    if ref.shape[1] != shown.shape[1]:
        rows = nearest(ref[0], shown[0])
    print(json.dumps(metrics(ref[:, rows], shown, bbox_diag(ref[0])), indent=1))


if __name__ == "__main__":
    main()
