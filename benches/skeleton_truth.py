#!/usr/bin/env python3
"""Ground truth for --skeleton: generated hierarchical LBS animations (../shared/tools/
make_lbs_anim.py, true tree `parents` and joints `heads`) fitted with the true bone count.

For each generated rig: the found tree must equal the true one as an undirected tree (fitted
bones named by the true bone whose weights overlap theirs most, a one-to-one assignment), every
joint lie within 1 % of the rest diagonal of the true joint (the head of the edge's child) and
the constrained fit reach E_RMS_r = 1000·RMS/(½·diag) ≤ 0.5.

    $PY benches/skeleton_truth.py [--tools ../shared/tools] [--out /tmp/skeleton_truth] \
        [--iterations N] [--lbfgs-iterations N] [--method reduced|linear|lbfgs|both]
"""

import argparse
import json
import os
import subprocess
import sys

import numpy as np
from scipy.optimize import linear_sum_assignment

RIGS = [  # (topology, bones, seed)
    ("chain", 8, 1),
    ("tree", 12, 2),
    ("tree", 20, 3),
    ("tree", 16, 4),
]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tools", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "tools"))
    ap.add_argument("--out", default="/tmp/skeleton_truth")
    ap.add_argument("--bin", default="target/release/examples/skeleton_truth")
    ap.add_argument("--iterations", type=int, default=30, help="linear iterations (free fit and re-fit)")
    ap.add_argument("--lbfgs-iterations", type=int, default=300, help="L-BFGS iterations (free fit and re-fit)")
    ap.add_argument("--method", default="reduced", help="the free fit's method (reduced, linear, lbfgs, both)")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    ok = True
    print("| topology | B | seed | tree equal | worst joint error (% diag) | E_RMS_r free | E_RMS_r skeleton |")
    print("|---|---|---|---|---|---|---|")
    for topo, nb, seed in RIGS:
        prefix = os.path.join(a.out, f"{topo}{nb}_{seed}")
        subprocess.run([sys.executable, os.path.join(a.tools, "make_lbs_anim.py"), "--out", prefix,
                        "-B", str(nb), "--topology", topo, "--seed", str(seed)],
                       check=True, stdout=subprocess.DEVNULL)
        truth = np.load(prefix + ".npz")
        out = subprocess.run([a.bin, prefix + ".pc2", prefix + ".obj", str(nb), "4",
                              str(a.iterations), str(a.lbfgs_iterations), a.method],
                             check=True, capture_output=True, text=True).stdout
        with open(prefix + ".skeleton.json", "w") as fh:
            fh.write(out)
        got = json.loads(out)
        n = truth["rest"].shape[0]
        wb = np.array(got["weight_bones"]).reshape(n, -1)
        wv = np.array(got["weight_values"]).reshape(n, -1)
        fitted = np.zeros((n, nb))
        np.add.at(fitted, (np.repeat(np.arange(n), wb.shape[1]), wb.ravel()), wv.ravel())
        overlap = fitted.T @ truth["weights"]
        rows, cols = linear_sum_assignment(-overlap)
        name = dict(zip(rows, cols))
        tp = truth["parents"]
        true_edges = {frozenset((b, int(p))) for b, p in enumerate(tp) if p >= 0}
        edges, worst = set(), 0.0
        diag = np.linalg.norm(truth["rest"].max(0) - truth["rest"].min(0))
        for b, p in enumerate(got["parents"]):
            if p < 0:
                continue
            e = frozenset((name[b], name[p]))
            edges.add(e)
            if e in true_edges:
                child = name[b] if tp[name[b]] == name[p] else name[p]
                worst = max(worst, np.linalg.norm(np.array(got["joints"][b]) - truth["heads"][child]) / diag)
        equal = edges == true_edges
        if not equal:
            fmt = lambda es: sorted(tuple(sorted(e)) for e in es)  # noqa: E731
            print(f"  {topo}{nb}: found, not true {fmt(edges - true_edges)}; missed {fmt(true_edges - edges)}",
                  file=sys.stderr)
        e_free, e_tree = 2 * got["free_erms_diag"], 2 * got["tree_erms_diag"]
        ok &= equal and worst <= 0.01 and e_tree <= 0.5
        print(f"| {topo} | {nb} | {seed} | {'yes' if equal else 'NO'} | {100 * worst:.3f} | {e_free:.3f} | {e_tree:.3f} |")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
