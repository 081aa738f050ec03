#!/usr/bin/env python3
"""Where a skinfit run spends its CPU time, by phase of the default method.

usage: benches/perf_phases.py -- SKINFIT_ARGS...      (e.g. -- target/release/skinfit compress
       IN.pc2 OUT.glb --mesh IN.obj --bones 20 -j 1 -f -q)

Records the command with `perf record --call-graph dwarf` (run it with -j 1, so that the shares
add up), then counts each sample once, in the first phase below that any frame of its stack
belongs to (so the clustering's own weight solves count as clustering). Prints a Markdown table.
"""
import collections
import subprocess
import sys
import tempfile

PHASES = [
    ("clustering initialisation (trajectory and rigid k-means)", ["skinfit_core::init::"]),
    ("the trajectory basis (range finder, C = UᵀV)", ["skinfit_core::basis::"]),
    ("weight update: the per-vertex simplex QPs", ["weights::Context::solve_vertex", "weights::SimplexQp"]),
    ("weight update: T_bᵀU products, Q's 4×4 moments",
     ["weights::project_rows", "weights::pair_moments", "weights::row_transforms",
      "weights::update_reduced", "weights::solve_all"]),
    ("rigid bone update from moments (S_bc, Z_b, UᵖZ_b, a rotation per bone and frame)",
     ["reduced::update_rigid", "reduced::bone_update"]),
    ("Anderson acceleration (and its rotation projection), re-seeding, the loop",
     ["anderson::", "reduced::Frame", "reduced::errors", "linear::reseed", "reduced::solve"]),
    ("reading, writing, measuring the written file",
     ["skinfit_cli::", "skinfit_core::metrics::", "skinfit_core::fit::"]),
]
REST = "the rest (process start, allocator, thread pool)"


def classify(stack):
    for name, keys in PHASES:
        if any(k in frame for frame in stack for k in keys):
            return name
    return REST


def main():
    if "--" not in sys.argv:
        sys.exit(__doc__)
    cmd = sys.argv[sys.argv.index("--") + 1:]
    with tempfile.TemporaryDirectory() as tmp:
        data = f"{tmp}/perf.data"
        subprocess.run(["perf", "record", "-q", "--call-graph", "dwarf,32768", "-F", "1500",
                        "-o", data, *cmd], check=True)
        text = subprocess.run(["perf", "script", "-i", data], capture_output=True, text=True,
                              errors="replace", check=True).stdout
    counts = collections.Counter()
    for sample in text.split("\n\n"):
        stack = [l.strip() for l in sample.splitlines()[1:] if l.strip()]
        if stack:
            counts[classify(stack)] += 1
    total = sum(counts.values())
    print("| phase | share of the CPU samples |\n|---|---|")
    for name, _ in PHASES + [(REST, None)]:
        if counts[name]:
            print(f"| {name} | {100 * counts[name] / total:.0f} % |")
    print(f"\n{total} samples")


if __name__ == "__main__":
    main()
