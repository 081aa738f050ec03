#!/usr/bin/env python3
"""Writes the Dem Bones comparison tables into docs/benchmarks.md (section "peers").

usage: table.py DOC.md WORKDIR NAME...

For each NAME, WORKDIR holds NAME.dembones.json (dembones.py), NAME.report.json (skinfit's
--report), NAME.three.json (score.py on the file as three.js plays it) and NAME.run.json
(whole-process wall time and peak RSS of `skinfit compress`), plus meta.json (date, machine).
"""

import json
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from mdsection import splice_section  # noqa: E402

# Diagonal behind Le & Deng's published horse-gallop E_RMS (their rest pose, not frame 0).
PUBLISHED_DIAG = {"horse-gallop": 2.3377}


def load(workdir, name, kind):
    with open(os.path.join(workdir, f"{name}.{kind}.json")) as f:
        return json.load(f)


def erms_r(err, diag=None):
    """1000 * rms / (diag / 2)."""
    return 2000.0 * err["rms"] / (diag or err["diag"])


def stopped(rep):
    """How each solver phase ended, e.g. "reduced: converged (31)"."""
    return "; ".join(f"{s['phase']}: {s['by']} ({s['iterations']})"
                     for g in rep.get("groups", []) for s in g.get("stopped", []))


def verdict(ok):
    return "yes" if ok else "**no**"


def method_words(meta, workdir, names):
    """`--method M` when the run asked for one, else the default's name from a report."""
    if meta.get("method"):
        return f"`--method {meta['method']}`"
    return f"its default method (`{load(workdir, names[0], 'report')['method']}`, no method option)"


def main():
    doc, workdir, names = sys.argv[1], sys.argv[2], sys.argv[3:]
    meta = json.load(open(os.path.join(workdir, "meta.json")))
    timing = [
        "| input | N × P | B, K | Dem Bones solve (s) | skinfit whole process (s) | skinfit / Dem Bones "
        "| goal ≤ 0.30 | CPU s Dem Bones | CPU s skinfit | CPU ratio | skinfit peak RSS (MiB) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    errors = [
        "| input | E_RMS_r Dem Bones | E_RMS_r skinfit (report) | E_RMS_r skinfit (three.js) | ratio | goal ≤ 0.6 "
        "| DisPer % Dem Bones | DisPer % skinfit | ratio | MaxAvgDist Dem Bones | MaxAvgDist skinfit | ratio "
        "| skinfit stopped |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    notes = []
    for name in names:
        db, rep = load(workdir, name, "dembones"), load(workdir, name, "report")
        three, run = load(workdir, name, "three"), load(workdir, name, "run")
        de, se = db["error"], three
        wall_ratio = run["wall_seconds"] / db["seconds"]
        timing.append(
            f"| {name} | {db['vertices']} × {db['frames']} | {rep['bones']}, {rep['max_influences']} "
            f"| {db['seconds']:.2f} | {run['wall_seconds']:.2f} | {wall_ratio:.3f} | {verdict(wall_ratio <= 0.30)} "
            f"| {db['cpu_seconds']:.2f} | {run['cpu_seconds']:.2f} | {run['cpu_seconds'] / db['cpu_seconds']:.3f} "
            f"| {run['max_rss_kib'] / 1024:.0f} |"
        )
        e_ratio = erms_r(se) / erms_r(de)
        errors.append(
            f"| {name} | {erms_r(de):.4f} | {erms_r(rep['error']):.4f} | {erms_r(se):.4f} | {e_ratio:.3f} "
            f"| {verdict(e_ratio <= 0.6)} | {de['disper']:.4f} | {se['disper']:.4f} "
            f"| {se['disper'] / de['disper']:.3f} | {de['max_avg_dist']:.5f} | {se['max_avg_dist']:.5f} "
            f"| {se['max_avg_dist'] / de['max_avg_dist']:.3f} | {stopped(rep)} |"
        )
        if db["bones"] != db["bones_requested"]:
            notes.append(f"- {name}: Dem Bones ended with {db['bones']} of the {db['bones_requested']} bones asked for.")
        if name in PUBLISHED_DIAG:
            d = PUBLISHED_DIAG[name]
            notes.append(
                f"- {name} with the published diagonal {d} (instead of frame 0's {de['diag']:.4f}): "
                f"Dem Bones {erms_r(de, d):.3f}, skinfit {erms_r(se, d):.3f} "
                "(Le & Deng's SSDR with affine bones, B = 20: 2.80)."
            )
    text = "\n".join([
        "## skinfit and Dem Bones side by side",
        "",
        f"Measured {meta['date']} on {meta['machine']}, load average {meta['load']} at the start; "
        f"skinfit {meta['commit']}, {meta['dembones']}. Both with {meta['threads']} threads, rigid bones, "
        f"the same B and K; Dem Bones with nIters 30, OMP_WAIT_POLICY={meta.get('omp_wait', 'unset')} and its other "
        f"defaults, skinfit with {method_words(meta, workdir, names)} and its other defaults. "
        "Regenerate with `benches/peers/compare.sh`.",
        "",
        "Time: Dem Bones' solve alone (`compute()`, input already in memory) against skinfit's whole "
        "process (`skinfit compress`: read, fit, write the .glb, re-measure the written file). "
        "CPU seconds (user + system, all threads) are less sensitive to other load on the machine.",
        "",
        *timing,
        "",
        "Error: E_RMS_r = 1000·rms/(½·diag), diag = frame 0's bounding-box diagonal; DisPer and "
        "MaxAvgDist as in docs/error-targets.md. Dem Bones' figures are computed from its weights and "
        "transforms; skinfit's from the written .glb as its report states it and as three.js plays it "
        "(`tests/e2e/play.mjs`, compared with the input .pc2: the acceptance figure; every ratio "
        "uses it).",
        "",
        *errors,
        "",
        *notes,
    ])
    splice_section(doc, "peers", text)


if __name__ == "__main__":
    main()
