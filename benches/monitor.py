#!/usr/bin/env python3
"""Runs a command and logs, for each line it prints on stderr, the time since the start and
the command's resident memory then; between lines, a line whenever the memory moved by 16 MiB. At the end: the
wall time and the peak RSS (the kernel's ru_maxrss, the figure GNU time reports), as JSON.

usage: monitor.py LOG JSON -- COMMAND ARGS...

With `skinfit compress -v`, whose stderr names each phase (reading, fitting, writing …), the
log shows how long each phase took and how much memory it held.
"""

import json
import os
import resource
import subprocess
import sys
import threading
import time


def rss_kib(pid):
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return 0


def main():
    if len(sys.argv) < 5 or sys.argv[3] != "--":
        raise SystemExit(__doc__)
    log_path, json_path, cmd = sys.argv[1], sys.argv[2], sys.argv[4:]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, bufsize=1)
    lock = threading.Lock()
    log = open(log_path, "w")

    last = [0]

    def write(what, only_if_grown=False):
        with lock:
            rss = rss_kib(child.pid)
            if only_if_grown and abs(rss - last[0]) < 16 * 1024:
                return
            last[0] = rss
            log.write(f"{time.perf_counter() - t0:9.2f} s {rss / 1024:8.0f} MiB  {what}\n")
            log.flush()

    def sample():
        # a line whenever the memory moved by 16 MiB or more since the last line
        while child.poll() is None:
            time.sleep(0.5)
            write("(memory)", only_if_grown=True)

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    for line in child.stderr:
        write(line.rstrip())
    code = child.wait()
    wall = time.perf_counter() - t0
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    write(f"exit {code}")
    with open(json_path, "w") as f:
        json.dump({"wall_seconds": wall, "cpu_seconds": usage.ru_utime + usage.ru_stime,
                   "max_rss_kib": usage.ru_maxrss, "exit_code": code}, f)


if __name__ == "__main__":
    main()
