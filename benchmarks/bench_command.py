"""The whole command as a user times it (issue 17): ``arraycal solve`` from CSV files on disk
to the solution, against a peer a user would write, both as whole processes; printed, not
asserted.

For each array size (default 25, 100 and 400 sensors: square grids at 25 m, 20-40 m deep, as
``bench_solve.py``) it simulates two passes at 5 Hz, H-H(5) equipment (lines over every
column, then over every row), writes them as contract pass directories with ``layout.csv`` and
the truth, then times, each as its own process (wall time, and its peak resident memory from
``os.wait4``, in a small process between this one and it: ``measure.py``):

- the command: ``python -m arraycal solve pass1 pass2 --array layout.csv --out sol --quiet``
  (figures on, as by default; the package's bytecode compiled before, as a user's runs after
  the first find it);
- the peer: ``python benchmarks/peer_lm.py pass1 pass2 --array layout.csv --out peer``
  (numpy's loadtxt, per-sensor scipy least_squares, LM with finite differences, the paper's
  model, from the layout), and their ratio;

and, in this process, the solve from passes already in memory (``api.solve_passes``: prepare
and the joint solve, what ``bench_solve.py`` times), under the command's process settings
(``arraycal.cli``'s: no transparent huge pages for numpy, large blocks given back). Then each
size's time and memory against the 100-sensor case (growth). Mean errors against the truth
are printed for both.

Run: ``python benchmarks/bench_command.py [SIZES...] [--no-peer N ...] [--repeat R]`` (about 15
minutes with 400 sensors, most of it the peer at 400 and writing its 1.6 GB of CSV). With
``--repeat R`` the command and the peer run R times each, alternating, and the in-process solve
R times: their medians are printed, with every run's time (this machine's speed wanders by a
third from one minute to the next: one run of each says little).
"""

import argparse
import compileall
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import replace
from math import isqrt
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
from bench_solve import grid_scenario

import arraycal.cli  # noqa: F401  (the command's process settings, for the in-process solve)
from arraycal.api import solve_passes
from arraycal.data import Layout
from arraycal.estimate import SolveSettings
from arraycal.frames import angle_diff_deg
from arraycal.io.passdir import read_layout, read_pass, write_layout, write_pass
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def write_case(n, root):
    """Simulate an n-sensor grid, write pass1/, pass2/, layout.csv and truth.csv into ``root``;
    returns the number of sensor rows written."""
    nx = isqrt(n)
    passes, truth, layout = simulate(grid_scenario(nx, n // nx), "H-H(5)", seed=1)
    rows = 0
    for p in passes:
        first = next(iter(p.sensors))
        write_pass(replace(p, sensors={first: p.sensors[first]}), root / p.name)
        rows += _write_sensors(p.sensors, root / p.name / "sensors.csv")
    write_layout(layout, root / "layout.csv")
    write_layout(
        Layout(truth.ids, truth.pose, np.full((len(truth.ids), 2), np.nan)), root / "truth.csv"
    )
    return rows


def _write_sensors(sensors, path):
    """sensors.csv by pyarrow's writer (shortest round-trip floats, no quotes): the contract's
    long format, sensor after sensor, as arraycal's own writer would lay it out."""
    ids = list(sensors)
    size = [len(sensors[s].time_s) for s in ids]
    table = pa.table(
        {
            "time_s": np.concatenate([sensors[s].time_s for s in ids]),
            "sensor_id": pa.DictionaryArray.from_arrays(
                np.repeat(np.arange(len(ids), dtype=np.int32), size), pa.array(ids)
            ),
            **{
                c: np.concatenate([sensors[s].b_nT[:, i] for s in ids])
                for i, c in enumerate(("bx_nT", "by_nT", "bz_nT"))
            },
        }
    )
    with open(path, "wb") as f:
        f.write(b"time_s,sensor_id,bx_nT,by_nT,bz_nT\n")
        pacsv.write_csv(table, f, pacsv.WriteOptions(include_header=False, quoting_style="none"))
    return sum(size)


def run(cmd):
    """(wall s, peak RSS MB) of ``cmd`` run as a process of its own (importing this checkout's
    arraycal), by ``measure.py``: a small process between this one and the command, so that
    the command's peak is its own and not this process's (``measure.py``'s docstring); raises
    if it fails."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    env.pop("PYTHONDONTWRITEBYTECODE", None)  # (a user's runs find the bytecode: ``main``)
    done = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / "measure.py"), *map(str, cmd)],
        capture_output=True,
        text=True,
        env=env,
    )
    try:
        got = json.loads(done.stdout.strip().splitlines()[-1])
    except (IndexError, ValueError):
        raise RuntimeError(f"measure.py failed: {done.stderr}") from None
    if got["exit"] not in (0, 4, 5):
        raise RuntimeError(f"{' '.join(map(str, cmd))} exited {got['exit']}: {done.stderr}")
    return got["wall_s"], got["peak_mb"]


def _summary(runs):
    """(median wall s, largest peak MB) of ``run``'s results."""
    return float(np.median([r[0] for r in runs])), max(r[1] for r in runs)


def _spread(runs):
    """The runs' wall times, where there are several (their median is printed)."""
    if len(runs) < 2:
        return ""
    return "   (median of " + ", ".join(f"{r[0]:.2f}" for r in runs) + ")"


def errors(path, truth):
    """Mean 3-D position error (m) and mean largest angle error (deg) of a CSV of poses."""
    est = read_layout(path)
    idx = est.index()
    e = []
    for k, sid in enumerate(truth.ids):
        p, t = est.pose[idx[sid]], truth.pose[k]
        d = angle_diff_deg(np.degrees(p[3:]), np.degrees(t[3:]))
        e.append((np.linalg.norm(p[:3] - t[:3]), np.abs(d).max()))
    return np.mean(e, axis=0)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("sizes", nargs="*", type=int, default=[25, 100, 400])
    ap.add_argument("--no-peer", nargs="*", type=int, default=[], help="sizes without the peer")
    ap.add_argument(
        "--repeat", type=int, default=1, help="runs of each, alternating (the median printed)"
    )
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    # the package's bytecode written first, as a user's every run after the first finds it (a
    # shell with PYTHONDONTWRITEBYTECODE, as this machine's, compiled the package in every
    # command: 0.2-0.3 s of its start)
    compileall.compile_dir(ROOT / "arraycal", quiet=1)
    print(f"load average before: {os.getloadavg()}", flush=True)
    results = {}
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            d = Path(tmp)
            t = time.perf_counter()
            rows = write_case(n, d)
            size = sum(f.stat().st_size for f in d.rglob("*.csv")) / 1e6
            print(
                f"{n} sensors: {rows:,} sensor rows, {size:.0f} MB of CSV "
                f"(simulated and written in {time.perf_counter() - t:.0f} s)",
                flush=True,
            )
            passes = [str(d / "pass1"), str(d / "pass2")]
            lay = ["--array", str(d / "layout.csv")]
            cmd = [sys.executable, "-m", "arraycal", "solve", *passes, *lay, "--quiet"]
            cmd += ["--out", str(d / "sol")]
            peer_cmd = [sys.executable, str(ROOT / "benchmarks" / "peer_lm.py"), *passes, *lay]
            peer_cmd += ["--out", str(d / "peer")]
            runs, peer_runs = [], []
            for _ in range(args.repeat):  # alternating: the machine's wander falls on both
                runs.append(run(cmd))
                if n not in args.no_peer:
                    peer_runs.append(run(peer_cmd))
            ours = _summary(runs)
            truth = read_layout(d / "truth.csv")
            e_ours = errors(d / "sol" / "solution.csv", truth)
            print(
                f"  command  arraycal solve            {ours[0]:7.2f} s {ours[1]:7.0f} MB   "
                f"error {e_ours[0]:.4f} m {e_ours[1]:.4f} deg" + _spread(runs),
                flush=True,
            )
            peer = None
            if peer_runs:
                peer = _summary(peer_runs)
                e_peer = errors(d / "peer" / "peer.csv", truth)
                print(
                    f"  peer     least_squares per sensor  {peer[0]:7.2f} s {peer[1]:7.0f} MB   "
                    f"error {e_peer[0]:.4f} m {e_peer[1]:.4f} deg   "
                    f"ratio peer / command {peer[0] / ours[0]:.1f}" + _spread(peer_runs),
                    flush=True,
                )
            data = [read_pass(p) for p in passes]
            layout = read_layout(d / "layout.csv")
            times = []
            for _ in range(args.repeat):
                t = time.perf_counter()
                solve_passes(data, SolveSettings(start="layout"), layout)
                times.append(time.perf_counter() - t)
            inproc = float(np.median(times))
            print(
                f"  in-process solve (prepare + joint NLP, passes in memory) {inproc:7.2f} s"
                + _spread([(t, 0) for t in times])
            )
            del data
            gc.collect()
            results[n] = (ours, peer, inproc)
    base = results.get(100)
    if base:
        print("growth against 100 sensors (time, memory):")
        for n, (ours, peer, inproc) in results.items():
            print(
                f"  {n:4d} sensors: command x{ours[0] / base[0][0]:.2f} time, "
                f"x{ours[1] / base[0][1]:.2f} memory; in-process solve x{inproc / base[2]:.2f}"
                + (f"; peer x{peer[0] / base[1][0]:.2f} time" if peer and base[1] else "")
            )
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
