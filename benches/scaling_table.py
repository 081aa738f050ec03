#!/usr/bin/env python3
"""Writes the sections "scaling" and "brainstem" of docs/benchmarks.md from scaling.sh's runs.

usage: scaling_table.py DOC.md WORKDIR THREADS NAME...

WORKDIR holds NAME.report.json (skinfit's --report) and NAME.run.json (wall time, peak RSS)
for each synthetic NAME, and the same for "brainstem" when it ran. The exponent is the least
squares slope of log(time) against log(N·P).
"""

import json
import math
import os
import platform
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "peers"))
from mdsection import splice_section  # noqa: E402


def load(workdir, name, kind):
    try:
        with open(os.path.join(workdir, f"{name}.{kind}.json")) as f:
            return json.load(f)
    except (FileNotFoundError, json.JSONDecodeError):
        return None


def slope(xs, ys):
    """Least-squares slope of log y against log x."""
    lx, ly = [math.log(x) for x in xs], [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    sxx = sum((a - mx) ** 2 for a in lx)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly)) / sxx


def f32_bytes(rep):
    return rep["vertices"] * rep["frames"] * 12


def stopped(rep):
    """How each solver phase ended, e.g. "reduced: converged (31)"."""
    return "; ".join(f"{s['phase']}: {s['by']} ({s['iterations']})"
                     for g in rep.get("groups", []) for s in g.get("stopped", []))


def machine(threads):
    cpu = next((l.split(":", 1)[1].strip() for l in open("/proc/cpuinfo") if l.startswith("model name")),
               platform.machine())
    return (f"Measured {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())} on {os.cpu_count()} cores ({cpu}), "
            f"load average {os.getloadavg()[0]:.2f} at the end, `-j {threads}`.")


def failure(rep, run):
    if rep is None:
        return "no report was written"
    return f"{rep.get('message', 'failed')} (exit {rep.get('exit_code')}, after {run['wall_seconds']:.1f} s)"


def main():
    doc, workdir, threads, names = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
    method = os.environ.get("METHOD", "")
    flag = f" --method {method}" if method else ""
    rows = [
        "| N | P | N·P | B | wall (s) | fit + I/O in-process (s) | peak RSS (MiB) | RSS / f32 positions "
        "| E_RMS_r | stopped |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    points = []
    for name in names:
        rep, run = load(workdir, name, "report"), load(workdir, name, "run")
        if rep is None or rep.get("status") != "ok":
            rows.append(f"| {name} | | | | failed: {failure(rep, run)} | | | | | |")
            continue
        np_ = rep["vertices"] * rep["frames"]
        rss = run["max_rss_kib"] * 1024
        rows.append(
            f"| {rep['vertices']} | {rep['frames']} | {np_:.3g} | {rep['bones']} | {run['wall_seconds']:.2f} "
            f"| {rep['seconds']:.2f} | {rss / 2**20:.0f} | {rss / f32_bytes(rep):.2f} "
            f"| {2 * rep['error']['erms_diag']:.4f} | {stopped(rep)} |"
        )
        points.append((np_, run["wall_seconds"], rss))
    fit = ""
    if len(points) >= 2:
        xs = [p[0] for p in points]
        t_exp = slope(xs, [p[1] for p in points])
        m_exp = slope(xs, [p[2] for p in points])
        fit = (f"Least-squares fit over the {len(points)} sizes ({min(xs):.3g} to {max(xs):.3g} vertex-frames): "
               f"**time ∝ (N·P)^{t_exp:.2f}** (goal ≤ 1.0), peak RSS ∝ (N·P)^{m_exp:.2f}. "
               "The small sizes carry a fixed start-up cost (process, reading, writing), which lowers the exponent.")
    splice_section(doc, "scaling", "\n".join([
        "## Scaling with N·P",
        "",
        machine(threads) + " Inputs: exact LBS animations from `make_lbs_anim.py` (random bone tree, "
        "K = 4, frame 0 = rest, B as in the table) fitted with `skinfit compress IN.pc2 OUT.glb --mesh IN.obj "
        f"--bones B --max-influences 4{flag}`; wall = the whole process, peak RSS from `/usr/bin/time -v`. "
        "Regenerate with `benches/scaling.sh`.",
        "",
        *rows,
        "",
        fit,
    ]))

    rep, run = load(workdir, "brainstem", "report"), load(workdir, "brainstem", "run")
    if run is None:
        return
    if rep is None or rep.get("status") != "ok":
        body = [f"`skinfit compress BrainStem.glb --bones 18 --max-influences 4{flag}` failed: {failure(rep, run)}; "
                f"peak RSS {run['max_rss_kib'] / 1024:.0f} MiB."]
    else:
        rss = run["max_rss_kib"] * 1024
        wall = run["wall_seconds"]
        body = [
            "| N × P | wall (s) | goal ≤ 30 s | peak RSS (MiB) | goal ≤ 600 MiB | E_RMS_r | DisPer % | stopped |",
            "|---|---|---|---|---|---|---|---|",
            f"| {rep['vertices']} × {rep['frames']} | {wall:.1f} | {'yes' if wall <= 30 else '**no**'} "
            f"| {rss / 2**20:.0f} | {'yes' if rss <= 600 * 2**20 else '**no**'} "
            f"| {2 * rep['error']['erms_diag']:.4f} | {rep['error']['disper']:.4f} | {stopped(rep)} |",
        ]
    log_path = os.path.join(workdir, "brainstem.log")
    if os.path.exists(log_path):
        # the phase lines and the memory samples, iterations dropped (they would be most lines)
        kept = [l.rstrip() for l in open(log_path) if "iteration" not in l]
        body += ["", "Time since the start, resident memory, and what skinfit was doing (`-v`; "
                 "`(memory)` lines mark growth of 16 MiB or more):", "", "```", *kept, "```"]
    splice_section(doc, "brainstem", "\n".join([
        "## BrainStem: 44.7 M vertex-frames",
        "",
        machine(threads) + f" `skinfit compress BrainStem.glb OUT.glb --bones 18 --max-influences 4{flag}` "
        "(skinned input: baked to world-space positions, then re-fitted).",
        "",
        *body,
    ]))


if __name__ == "__main__":
    main()
