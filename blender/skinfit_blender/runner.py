"""Runs `skinfit compress` as a child process and follows its progress.

skinfit with `-v` prints each phase (`skinfit: fitting …`) and every solver iteration
(`skinfit:   linear iteration 3: decrease 1.7e-1, ERMS 1.34`) on stderr; a failure ends with
one line `skinfit: error: …` and exit status 2 (bad input) or 1 (internal). An error target
not met within --max-bones is exit status 3 with one line naming the target and the error
reached; the best file is still written.
"""

import os
import re
import shutil
import subprocess
import threading

_ITERATION = re.compile(r"^skinfit:\s+(reduced|linear|lbfgs|skeleton-start|skeleton|skeleton-lbfgs)\s+iteration\s+(\d+):.*ERMS\s+([0-9.eE+-]+)")


# skinfit's default cap of the --skeleton re-fit (--skeleton-iterations)
SKELETON_ITERATIONS = 200
# the cap of L-BFGS on the rig (skinfit's --skeleton-lbfgs-iterations default; it stops earlier)
SKELETON_LBFGS_ITERATIONS = 300

# the exit status of a run whose error target was not met (the best file is written)
TARGET_MISSED = 3


class BinaryError(Exception):
    """The skinfit binary cannot be found or run."""


def find_binary(setting):
    """The absolute path of the skinfit binary: `setting` when given, else `skinfit` on PATH."""
    if not setting:
        found = shutil.which("skinfit")
        if not found:
            raise BinaryError("skinfit binary not found on PATH: set its path in the add-on's preferences")
        return found
    path = os.path.abspath(os.path.expanduser(setting))
    if not os.path.isfile(path):
        raise BinaryError(f"skinfit binary not found: '{path}' does not exist")
    if not os.access(path, os.X_OK):
        raise BinaryError(f"skinfit binary '{path}' is not executable")
    return path


def compress_args(binary, pc2, obj, glb, report, options):
    """The command line for `options` (a mapping with the operator's settings)."""
    if options["budget"] == "BONES":
        bones = options["bones"]
        count = ["--bones", str(bones)]
    else:
        bones = options["max_bones"]  # skinfit lowers K to B for each B it tries
        flag = "--max-error" if options["budget"] == "MAX_ERROR" else "--max-distance"
        count = [flag, options["bound"].strip(), "--max-bones", str(bones)]
    args = [
        binary,
        "compress",
        pc2,
        glb,
        "--mesh",
        obj,
        "--report",
        report,
        *count,
        "--max-influences",
        str(min(options["max_influences"], bones)),
        "--method",
        options["method"],
        "--iterations",
        str(options["iterations"]),
        "--lbfgs-iterations",
        str(options["lbfgs_iterations"]),
        "--seed",
        str(options["seed"]),
        "--restarts",
        str(options["restarts"]),
        "--fps",
        repr(float(options["fps"])),
        "--force",
        "-v",
    ]
    if options["smooth"] > 0:
        args += ["--smooth", repr(float(options["smooth"]))]
    if options["skeleton"]:
        args.append("--skeleton")
    return args


def keep_args(binary, glb_in, glb_out, report, options):
    """The command line of a Keep Armature run (`--keep-skeleton` on the written glTF)."""
    if options["budget"] == "BONES":
        count = ["--bones", str(options["bones"])]
    else:
        flag = "--max-error" if options["budget"] == "MAX_ERROR" else "--max-distance"
        count = [flag, options["bound"].strip(), "--max-bones", str(options["max_bones"])]
    return [
        binary,
        "compress",
        glb_in,
        glb_out,
        "--keep-skeleton",
        "--report",
        report,
        *count,
        "--max-influences",
        str(options["max_influences"]),
        "--seed",
        str(options["seed"]),
        "--force",
        "-v",
    ]


class Job:
    """A running `skinfit compress`, its output collected by two reader threads."""

    def __init__(self, args, options):
        self.args = args
        # the reduced method's own stopping test usually ends it well before the linear cap
        budget = {
            "reduced": options["iterations"],
            "linear": options["iterations"],
            "lbfgs": options["lbfgs_iterations"],
            "skeleton-start": options["iterations"],
            "skeleton": SKELETON_ITERATIONS,
            "skeleton-lbfgs": SKELETON_LBFGS_ITERATIONS,
        }
        self._budget = budget
        self._phases = ["linear", "lbfgs"] if options["method"] == "both" else [options["method"]]
        if options["method"] in ("both", "reduced") and options["smooth"] > 0:
            self._phases = ["linear"]  # --smooth is linear only: skinfit skips L-BFGS
        if options["skeleton"]:
            # the rig's second start and the race of the two, the re-fit's alternation, then
            # L-BFGS on the rig
            self._phases = [p for p in self._phases if p != "lbfgs"] + [
                "skeleton-start",
                "skeleton",
                "skeleton-lbfgs",
            ]
        self.stdout, self.stderr = [], []
        self.phase, self.iteration, self.erms = None, 0, None
        try:
            self.process = subprocess.Popen(
                args,
                stdin=subprocess.DEVNULL,
                stdout=subprocess.PIPE,
                stderr=subprocess.PIPE,
                text=True,
                errors="replace",
            )
        except OSError as e:
            raise BinaryError(f"cannot run skinfit '{args[0]}': {e.strerror or e}") from e
        self._threads = [
            threading.Thread(target=self._read, args=(self.process.stdout, self.stdout), daemon=True),
            threading.Thread(target=self._read, args=(self.process.stderr, self.stderr), daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _read(self, stream, lines):
        for line in stream:
            line = line.rstrip("\n")
            lines.append(line)
            m = _ITERATION.match(line)
            if m:
                self.phase = m.group(1)
                self.iteration = int(m.group(2))
                self.erms = float(m.group(3))
                self.iterating = True
            elif line.startswith("skinfit: ") and not line.startswith("skinfit:  "):
                self.status = line[len("skinfit: ") :]
                self.iterating = False

    status = "starting"
    iterating = False  # the last line read is a solver iteration

    def poll(self):
        """The exit status, or None while running (output fully read once it is not None)."""
        rc = self.process.poll()
        if rc is not None:
            for t in self._threads:
                t.join()
        return rc

    def wait(self, timeout=None):
        self.process.wait(timeout)
        return self.poll()

    def fraction(self):
        """A rough share of the work done: iterations against their caps, phase by phase."""
        if self.phase is None:
            return 0.0
        total = sum(self._budget[p] for p in self._phases)
        done = 0
        for p in self._phases:
            if p == self.phase:
                done += min(self.iteration, self._budget[p])
                break
            done += self._budget[p]
        return min(0.99, done / max(total, 1))

    def text(self):
        """One line for the status bar."""
        if self.iterating:
            return (
                f"skinfit: {self.phase} iteration {self.iteration}, ERMS {self.erms:.4f}, "
                f"about {100 * self.fraction():.0f} % of the iteration caps  (Esc to cancel)"
            )
        return f"skinfit: {self.status}  (Esc to cancel)"

    def error_message(self):
        """skinfit's one-line message (or the end of its output) for a failed run."""
        for line in reversed(self.stderr):
            if line.startswith("skinfit: error: "):
                return line[len("skinfit: error: ") :]
        tail = [l for l in self.stderr if l.strip()][-3:]
        rc = self.process.returncode
        return f"skinfit exited with status {rc}" + (": " + " | ".join(tail) if tail else "")

    def target_message(self):
        """skinfit's one line naming the target and the error reached (exit status 3)."""
        for line in reversed(self.stderr):
            if line.startswith("skinfit: ") and " not met " in line:
                return line[len("skinfit: ") :]
        return "the error target was not met"

    def cancel(self):
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(5)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.poll()
