"""The real sea (issues 13 and 14): how the solver fares when the world leaves the paper's error
model, printed, not asserted.

The 24-sensor array of ``scenarios/realism24.toml`` (6 x 4 grid at 25 m, depths 20-40 m, L-L(5)
gear, its layout off by about 3 m) surveyed on two days by 40 m lawnmowers at headings 90 deg
apart, simulated in each case below with the scenario keys of ``arraycal.realism`` and solved
from the files on disk (``arraycal.api.simulate_to_dir`` and ``solve_dirs``, the CLI's path),
by the full method and by the paper's (``--method paper``), over several seeds:

- ``clean``: the paper's error model;
- ``drift``: every sensor's offset drifts (1-sigma 2 nT/h per axis plus a random walk of
  1 nT/sqrt(h)) and its pitch and roll creep (1-sigma 0.04 deg/h: about 0.01 deg, some 9 nT of
  main field, over a 14-minute pass);
- ``distant``: the monitor is a distant observatory that sees the fluctuation 10 % larger and
  3 s earlier;
- ``nomonitor``: no monitor station;
- ``clocks``: every sensor on its own clock (1-sigma 0.4 s and 20 ppm, synchronised at the
  start of day 1, so that day 2 is off by a further ~1.7 s per 20 ppm);
- ``moved``: one sensor (drawn per seed) knocked before day 2 by 0.3 m in a random horizontal
  direction and 1.5 deg in heading;
- ``all``: drift, distant monitor, own clocks and the knocked sensor together;
- (only with ``--cases``) ``offset``: the drift case's offset drift and random walk alone;
  ``creep``: its tilt creep alone.

By default the passes carry the file contract alone: pass.toml's ``[noise]`` table (an arraycal
extension) is removed, as an independent simulator would write it (``--noise-table`` keeps it).

Errors are against the truth of the last pass (the pose solution.csv reports; for the knocked
sensor its day-2 pose). Printed per case and method: the mean and largest position error (m)
and largest-angle attitude error (deg) over every sensor-run; the mean NEES of the 6-dof pose
over the sensors reported with a finite covariance, with the 95 % chi-square band of such a
mean; the sensors outside 3 sigma (NEES above the chi-square(6) point of 99.73 %, 20.06) with
status ``ok`` (of the sensor-runs with status ok); the solves' summed time; and the sensors
flagged, by status. A run the solver refuses (an error) is counted and named, not fatal.

    python benchmarks/realism.py [--seeds 5] [--cases clean,drift,...] [--workers 2]
"""

import argparse
import json
import multiprocessing
import sys
import tempfile
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from arraycal.api import simulate_to_dir, solve_dirs
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "realism24.toml"
METHODS = ("full", "paper")
POSE = ("x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg")
OUT3 = float(chi2.ppf(0.9973, 6))  # a 6-dof "3 sigma"

DRIFT = """
[sensor_drift]
offset_rate_nT_per_h = 2.0
random_walk_nT_per_sqrt_h = 1.0
tilt_creep_deg_per_h = 0.04
"""
OFFSET, CREEP = DRIFT.split("tilt_creep")[0], "\n[sensor_drift]\ntilt_creep_deg_per_h = 0.04\n"
DISTANT = """
[monitor]
gain = 1.1
lag_s = 3.0
"""
NO_MONITOR = """
[monitor]
present = false
"""
CLOCKS = """
[sensor_clocks]
own = "all"
offset_s = 0.4
drift_ppm = 20.0
"""


def moved(seed, ids):
    """A [[moves]] table: one sensor drawn per seed, 0.3 m and 1.5 deg before day 2."""
    rng = np.random.default_rng([seed, 99])
    sid = ids[int(rng.integers(len(ids)))]
    a = rng.uniform(0, 2 * np.pi)
    dx, dy = 0.3 * float(np.cos(a)), 0.3 * float(np.sin(a))
    return (
        f'\n[[moves]]\nsensor = "{sid}"\npass = "day2"\n'
        f"dx_m = {dx!r}\ndy_m = {dy!r}\ndheading_deg = 1.5\n"
    )


CASES = {
    "clean": lambda seed, ids: "",
    "drift": lambda seed, ids: DRIFT,
    "distant": lambda seed, ids: DISTANT,
    "nomonitor": lambda seed, ids: NO_MONITOR,
    "clocks": lambda seed, ids: CLOCKS,
    "moved": moved,
    "all": lambda seed, ids: DRIFT + DISTANT + CLOCKS + moved(seed, ids),
    # not run by default: the drift case's two halves apart
    "offset": lambda seed, ids: OFFSET,
    "creep": lambda seed, ids: CREEP,
}
DEFAULT = ("clean", "drift", "distant", "nomonitor", "clocks", "moved", "all")


def strip_noise_table(pass_toml):
    """Remove the ``[noise]`` table from a pass.toml (what the file contract alone carries)."""
    lines, out, skip = pass_toml.read_text().splitlines(), [], False
    for line in lines:
        if line.strip().startswith("["):
            skip = line.strip() == "[noise]"
        if not skip:
            out.append(line)
    pass_toml.write_text("\n".join(out) + "\n")


def errors_against_truth(solution, truth):
    """Per sensor (status, position error m, attitude error deg, NEES or NaN, whether it was
    knocked) of a solution.json against a truth.json (for a sensor that moved, the pose of the
    last pass it moved in)."""
    last = {}
    for name in truth.get("moved_pose_m_deg", {}):
        last.update(truth["moved_pose_m_deg"][name])  # passes in order: the latest wins
    rows = []
    for s in solution["sensors"]:
        sid = s["sensor_id"]
        true = np.array(last.get(sid, truth["sensors"][sid]["pose_m_deg"]), float)
        est = np.array([s[c] for c in POSE], float)
        e = est - true
        e[3:] = (e[3:] + 180.0) % 360.0 - 180.0
        cov = np.array(s["covariance"]["matrix"], float)
        nees = np.nan
        if np.all(np.isfinite(cov)) and np.all(np.isfinite(e)):
            try:
                np.linalg.cholesky(cov)
                nees = float(e @ np.linalg.solve(cov, e))
            except np.linalg.LinAlgError:
                pass
        e_s, e_o = float(np.linalg.norm(e[:3])), float(np.abs(e[3:]).max())
        rows.append((s["status"], e_s, e_o, nees, sid in last))
    return rows


def run(args):
    """One case and seed: simulate into a temporary directory, solve by each method, compare."""
    case, seed, noise_table = args
    warnings.simplefilter("ignore")
    out = {}
    with tempfile.TemporaryDirectory(prefix="realism-") as tmp:
        tmp = Path(tmp)
        ids = load_scenario(SCENARIO).sensor_ids
        scenario = tmp / f"{case}.toml"
        scenario.write_text(
            'format = "arraycal-scenario/1"\n'
            f'base = "{SCENARIO.resolve()}"\n'
            f'name = "realism24-{case}"\n' + CASES[case](seed, ids)
        )
        t0 = time.perf_counter()
        dirs = simulate_to_dir(scenario, tmp / "sim", seed=seed)
        sim_s = time.perf_counter() - t0
        if not noise_table:
            for d in dirs:
                strip_noise_table(Path(d) / "pass.toml")
        truth = json.loads((tmp / "sim" / "truth.json").read_text())
        for method in METHODS:
            t0 = time.perf_counter()
            try:
                solve_dirs(
                    dirs,
                    tmp / method,
                    tmp / "sim" / "layout.csv",
                    settings=SolveSettings(method=method),
                    figures=False,
                )
                solution = json.loads((tmp / method / "solution.json").read_text())
                rows, error = errors_against_truth(solution, truth), None
            except Exception as exc:  # a case the solver refuses: counted, not fatal
                rows, error = [], f"{type(exc).__name__}: {exc}"
            out[method] = (rows, error, time.perf_counter() - t0)
    return case, seed, sim_s, out


def band(n):
    """The 95 % band of the mean of n chi-square(6) NEES values."""
    return chi2.ppf(0.025, 6 * n) / n, chi2.ppf(0.975, 6 * n) / n


def _rows(results, method):
    """Every sensor-run's (status, errors, NEES, knocked) of one case's results by ``method``."""
    return [r for res in results for r in res[method][0]]


def summary_row(case, method, results):
    rows = _rows(results, method)
    failed = [res[method][1] for res in results if res[method][1]]
    wall = sum(res[method][2] for res in results)
    if not rows:
        return f"{case:<10} {method:<6} no solution ({len(failed)} runs refused: {failed[:1]})"
    status = np.array([r[0] for r in rows])
    e_s, e_o, nees = (np.array([r[i] for r in rows], float) for i in (1, 2, 3))
    have = np.isfinite(nees)
    lo, hi = band(max(int(have.sum()), 1))
    out3 = int(np.sum((nees > OUT3) & (status == "ok")))
    flagged = {s: int(np.sum(status == s)) for s in sorted(set(status)) if s != "ok"}
    flags = " ".join(f"{s} {n}" for s, n in flagged.items()) or "-"
    knocked = np.array([r[4] for r in rows])
    if knocked.any():
        flags += f"; knocked {int(np.sum(status[knocked] == 'moved'))}/{int(knocked.sum())} moved"
    mean_nees = f"{np.mean(nees[have]):8.2f}" if have.any() else f"{'-':>8}"
    line = (
        f"{case:<10} {method:<6} {len(results) - len(failed):4d} {np.mean(e_s):8.3f} "
        f"{np.max(e_s):8.3f} {np.mean(e_o):8.3f} {np.max(e_o):8.3f} {mean_nees} "
        f"{lo:5.2f}-{hi:<5.2f} {out3:4d}/{int(np.sum(status == 'ok')):<4d} {wall:6.0f}s  {flags}"
    )
    if failed:
        line += f"  ({len(failed)} runs refused: {failed[0][:80]})"
    return line


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1 per case (default 5)")
    ap.add_argument(
        "--cases",
        default=",".join(DEFAULT),
        help="comma-separated, of: " + ", ".join(CASES) + " (default: all but the last two)",
    )
    ap.add_argument("--workers", type=int, default=2, help="processes (default 2)")
    ap.add_argument(
        "--noise-table", action="store_true", help="keep pass.toml's [noise] (arraycal's extension)"
    )
    a = ap.parse_args(argv)
    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    unknown = [c for c in cases if c not in CASES]
    if unknown:
        ap.error(f"unknown case(s) {unknown}; choose from {', '.join(CASES)}")
    print(
        f"realism: {SCENARIO.relative_to(ROOT)} (24 sensors, L-L(5), day1 + day2), seeds "
        f"0-{a.seeds - 1}, " + ("with pass.toml [noise]" if a.noise_table else "contract only")
    )
    print(
        "errors against the last pass's truth (m, largest angle deg) over every sensor-run; NEES "
        "of the 6-dof pose over sensors with a finite covariance, with the 95 % chi-square band "
        f"of its mean; out3s: NEES > {OUT3:.2f} (chi-square(6) 99.73 %) among status ok"
    )
    print(
        f"{'case':<10} {'method':<6} {'runs':>4} {'e_s mean':>8} {'e_s max':>8} {'e_o mean':>8} "
        f"{'e_o max':>8} {'NEES':>8} {'band':<11} {'out3s/ok':>9} {'solve':>7}  flagged"
    )
    tasks = [(c, seed, a.noise_table) for c in cases for seed in range(a.seeds)]
    t0 = time.perf_counter()
    results = {c: [] for c in cases}
    with ProcessPoolExecutor(a.workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        pending = {c: a.seeds for c in cases}
        for case, _, _, out in pool.map(run, tasks):
            results[case].append(out)
            pending[case] -= 1
            if pending[case] == 0:
                for method in METHODS:
                    print(summary_row(case, method, results[case]), flush=True)
    if results.get("clean"):
        base = _mean_error(results["clean"])
        print(
            "full method's mean position error over the clean case's: "
            + ", ".join(f"{c} {_mean_error(r) / base:.2f}x" for c, r in results.items() if r)
        )
    print(f"total wall {time.perf_counter() - t0:.0f} s with {a.workers} workers")


def _mean_error(results, method="full"):
    rows = _rows(results, method)
    return float(np.mean([r[1] for r in rows])) if rows else np.nan


if __name__ == "__main__":
    sys.exit(main())
