#!/usr/bin/env python3
"""skinfit's Python call against py-dem-bones on the same numpy arrays, in one process, and
against the `skinfit compress` command's fit on the same input: time and E_RMS_r of each.

usage (from the checkout; the peers' venv has py-dem-bones 0.13.1, see ../shared/tools):
    maturin build --release -m crates/skinfit-py/Cargo.toml -o target/wheels
    pip install --no-deps --target .peers/skinfit-py target/wheels/skinfit-*.whl
    PYTHONPATH=.peers/skinfit-py ~/.cache/skinfit-peers/venv/bin/python \\
        benches/peers/python_api.py [--runs 3] [--threads 2] [--json OUT.json]

Cases: horse-gallop B = 20 and dembones-bone B = 10 (K = 4, ../shared/data/meshseq), frame 0
as the rest pose. Each tool gets `--threads` threads (Dem Bones: OMP_NUM_THREADS, set before it
loads). E_RMS_r = 2000 · rms / diag (diag: the rest pose's bounding-box diagonal), computed
from each tool's own weights and transforms with skinfit's metric (peerlib.metrics).

The CLI's fit time is read from `skinfit compress -v`'s stderr as it arrives: from the line
that starts fitting the mesh to the line of its last iteration (reading, writing and measuring
the file are outside it). The Python figure is the whole `skinfit.fit(...)` call (array
conversion, the fit, the error measurement). Each is the median of `--runs` runs (the ratio of
the fastest runs is printed too), CLI and Python alternating, each first in every other pair.
"""

import argparse
import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = pathlib.Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
from peerlib import bbox_diag, lbs, metrics, read_obj_faces, read_pc2  # noqa: E402

CASES = [("horse-gallop", 20), ("dembones-bone", 10)]
K = 4


def cli_fit_seconds(cli, pc2, obj, bones, threads, seed):
    """The CLI's fit time (see the module doc) and its report."""
    with tempfile.TemporaryDirectory() as tmp:
        out, report = os.path.join(tmp, "out.glb"), os.path.join(tmp, "r.json")
        proc = subprocess.Popen(
            [cli, "compress", str(pc2), "--mesh", str(obj), out, "-b", str(bones),
             "-k", str(K), "--seed", str(seed), "-j", str(threads), "-v", "--report", report],
            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True, bufsize=1,
        )
        start = last = None
        for line in proc.stderr:
            now = time.perf_counter()
            if start is None and line.startswith("skinfit: fitting "):
                start = now
            elif start is not None and " iteration " in line:
                last = now
        if proc.wait() != 0:
            raise SystemExit(f"skinfit compress failed on {pc2}")
        r = json.load(open(report))
        r = r[0] if isinstance(r, list) else r
        return last - start, r


def skinfit_fit(skinfit, rest, frames, bones, threads, seed):
    t0 = time.perf_counter()
    f = skinfit.fit(rest, frames, bones=bones, max_influences=K, seed=seed, threads=threads)
    return time.perf_counter() - t0, f


def dembones_fit(pdb, rest, frames, faces, bones, iters=30):
    p, n, _ = frames.shape
    db = pdb.DemBones()
    db.nIters, db.nB, db.nnz = iters, bones, K
    db.nV, db.nF, db.nS = n, p, 1
    db.fStart = np.array([0, p], dtype=np.int32)
    db.subjectID = np.zeros(p, dtype=np.int32)
    db.u = np.ascontiguousarray(rest.T)
    db.v = np.ascontiguousarray(frames.astype(np.float64).transpose(0, 2, 1).reshape(3 * p, n))
    db.fv = faces
    t0 = time.perf_counter()
    db.compute()
    seconds = time.perf_counter() - t0
    b = int(db.nB)
    w = np.asarray(db.get_weights(), dtype=np.float64).T
    m = np.asarray(db.m, dtype=np.float64).reshape(p, 4, b, 4).transpose(0, 2, 1, 3)
    return seconds, b, lbs(rest, w, m[:, :, :3, :])


def main():
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "meshseq"))
    ap.add_argument("--cli", default=os.environ.get("SKINFIT_BIN",
                                                     str(ROOT / "target" / "release" / "skinfit")))
    ap.add_argument("--json", help="write the rows here too")
    a = ap.parse_args()
    os.environ["OMP_NUM_THREADS"] = str(a.threads)
    import py_dem_bones as pdb
    import skinfit

    rows = []
    for name, bones in CASES:
        pc2 = pathlib.Path(a.data) / f"{name}.pc2"
        obj = pc2.with_suffix(".obj")
        frames = read_pc2(pc2)
        rest = frames[0].astype(np.float64)
        diag = bbox_diag(rest)
        cli_s, py_s = [], []
        for run in range(a.runs):
            # alternate which goes first, so that a change of the machine's load hits both
            for which in ("cli", "py") if run % 2 == 0 else ("py", "cli"):
                if which == "cli":
                    s, report = cli_fit_seconds(a.cli, pc2, obj, bones, a.threads, a.seed)
                    cli_s.append(s)
                else:
                    s, f = skinfit_fit(skinfit, rest, frames, bones, a.threads, a.seed)
                    py_s.append(s)
        ours = f.reconstruct(rest)
        ours_err = metrics(frames, ours, diag)
        assert abs(f.rms - report["groups"][0]["fit_error"]["rms"]) <= 1e-9 * f.rms
        db_s, db_bones, theirs = dembones_fit(pdb, rest, frames, read_obj_faces(obj), bones)
        db_err = metrics(frames, theirs, diag)
        row = {
            "case": name, "vertices": frames.shape[1], "frames": frames.shape[0],
            "bones": bones, "threads": a.threads, "runs": a.runs,
            "cli_fit_s": statistics.median(cli_s), "python_fit_s": statistics.median(py_s),
            "cli_runs_s": cli_s, "python_runs_s": py_s,
            "ratio": statistics.median(py_s) / statistics.median(cli_s),
            "ratio_of_fastest": min(py_s) / min(cli_s),
            "skinfit_erms_r": 2000 * ours_err["rms"] / diag,
            "dembones_s": db_s, "dembones_bones": db_bones,
            "dembones_erms_r": 2000 * db_err["rms"] / diag,
            "dembones": f"py-dem-bones {pdb.__version__}",
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    print()
    print("| input | B | skinfit.fit (s) | skinfit compress, fit (s) | Python / CLI (fastest) "
          "| skinfit E_RMS_r | py-dem-bones (s) | py-dem-bones E_RMS_r |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['case']} | {r['bones']} | {r['python_fit_s']:.2f} | {r['cli_fit_s']:.2f} "
              f"| {r['ratio']:.3f} ({r['ratio_of_fastest']:.3f}) | {r['skinfit_erms_r']:.3f} | {r['dembones_s']:.2f} "
              f"| {r['dembones_erms_r']:.3f} |")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(rows, f, indent=1)


if __name__ == "__main__":
    main()
