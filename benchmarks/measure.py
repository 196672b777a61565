"""Run a command; print its wall time, exit code and peak resident memory as JSON (its
stderr passed through): ``python benchmarks/measure.py CMD...``.

A process of its own, small, so that the peak is the command's alone: Linux counts in a
child's peak (``ru_maxrss``) the memory of the process it was forked from, folded in when the
child execs, so a benchmark that has just simulated and written 400 sensors' passes (1.4 GB
resident) measured its own peak, not the command's, when it ran the command itself.
"""

import json
import os
import subprocess
import sys
import time

if __name__ == "__main__":
    t = time.perf_counter()
    child = subprocess.Popen(sys.argv[1:], stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    wall = time.perf_counter() - t
    code = os.waitstatus_to_exitcode(status)
    print(json.dumps({"wall_s": wall, "peak_mb": usage.ru_maxrss / 1024, "exit": code}))
