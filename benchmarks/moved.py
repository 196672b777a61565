"""Sensors knocked between passes: how often the movement test (``arraycal.moved``) flags a
sensor that moved, and how often one that stayed (false alarms; target: at most 1 % of
sensor-runs).

The 24-sensor array (scenarios/array24.toml, L-L(5) equipment, its layout) surveyed on two days:
day 1 lines over every column, day 2 over every row (headings 90 deg apart). Per run one sensor,
drawn at random, is knocked before day 2 by 0.3 m (horizontal, random direction) or by 1.5 deg in
heading; in the clean runs nothing moves.

    python benchmarks/moved.py [RUNS]        # default 20 per case
"""

import multiprocessing
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from arraycal.api import solve_passes
from arraycal.arrays import line_pass
from arraycal.scenario import load_scenario, pass_plan
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
CASES = ("clean", "0.3 m", "1.5 deg")


def two_days(sc):
    xy = sc.sensor_pose[:, :2]
    xs, ys = np.unique(np.round(xy[:, 0], -1)), np.unique(np.round(xy[:, 1], -1))
    lo, hi = xy.min(axis=0) - 40.0, xy.max(axis=0) + 40.0
    cols = [
        ((x, lo[1]), (x, hi[1])) if k % 2 == 0 else ((x, hi[1]), (x, lo[1]))
        for k, x in enumerate(xs)
    ]
    rows = [
        ((lo[0], y), (hi[0], y)) if k % 2 == 0 else ((hi[0], y), (lo[0], y))
        for k, y in enumerate(ys)
    ]
    return [
        pass_plan(line_pass("day1", cols)),
        pass_plan(line_pass("day2", rows, start_time_s=86400.0)),
    ]


def one(args):
    case, seed = args
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario(ROOT / "scenarios" / "array24.toml")
        sc = replace(sc, passes=two_days(sc))
        rng = np.random.default_rng([seed, 99])
        knocked = sc.sensor_ids[int(rng.integers(len(sc.sensor_ids)))]
        change = np.zeros(6)
        if case == "0.3 m":
            a = rng.uniform(0, 2 * np.pi)
            change[:2] = 0.3 * np.array([np.cos(a), np.sin(a)])
        elif case == "1.5 deg":
            change[3] = np.radians(1.5)
        if case != "clean":
            sc = replace(sc, moves={(knocked, "day2"): change})
        passes, truth, layout = simulate(sc, "L-L(5)", seed, 0)
        sol = solve_passes(passes, None, layout)
    moved = {s.sensor_id for s in sol.sensors if s.status == "moved"}
    hit = case != "clean" and knocked in moved
    false = len(moved - ({knocked} if case != "clean" else set()))
    return hit, false, len(sol.sensors)


def main():
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 20
    ctx = multiprocessing.get_context("spawn")
    print(f"{'case':<8} {'runs':>5} {'detected':>9} {'false alarms (sensor-runs)':>27} {'wall':>6}")
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        for case in CASES:
            t0 = time.perf_counter()
            res = list(pool.map(one, [(case, seed) for seed in range(runs)]))
            hits = sum(r[0] for r in res)
            false = sum(r[1] for r in res)
            n = sum(r[2] - (case != "clean") for r in res)
            det = "-" if case == "clean" else f"{hits}/{runs}"
            print(
                f"{case:<8} {runs:5d} {det:>9} {false:>10d} of {n:<6d} ({100 * false / n:.2f} %)"
                f" {time.perf_counter() - t0:5.0f}s"
            )


if __name__ == "__main__":
    main()
