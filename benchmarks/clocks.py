"""Sensors on clocks of their own (issue 14, item 1): accuracy and speed, printed, not asserted.

1. The 24-sensor array (``scenarios/array24.toml``, L-L(5)) over several seeds, its simulated
   passes re-stamped as autonomous loggers' clocks would stamp them (a sample taken at
   navigation time T stamped T - offset - drift (T - T0)), in four cases:

   - ``shared``: every sensor on the navigation's clock (today's data);
   - ``one own``: one sensor (A009) 0.4 s late and drifting 20 ppm, declared ``own`` in the
     layout's ``clock`` column;
   - ``one undeclared``: the same data, the layout silent (the sensor should be flagged);
   - ``all own``: every sensor on its own clock, offsets and drifts drawn (1-sigma 0.4 s and
     20 ppm), every sensor declared.

   Printed per case: mean position and attitude error, mean NEES of the 6-dof pose (6 for an
   honest covariance), sensors outside 3 sigma (NEES above 20.06) reported ``ok``, statuses
   other than ok, the clocks' errors in sigmas, and the wall time of ``solve_passes``.
2. The joint NLP of 100 sensors (the grid of ``bench_solve.py``, two passes, H-H(5)): one solve
   with no sensor on its own clock against the same data with every sensor declared ``own``
   (21 unknowns per block in place of 20, 400 clock unknowns): the cost of the clocks.

Run: ``python benchmarks/clocks.py [--seeds 5]`` (about three minutes on the 2-core machine).
"""

import argparse
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from arraycal.api import solve_passes
from arraycal.data import Series
from arraycal.estimate import solve
from arraycal.prepare import prepare
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_solve import grid_scenario  # noqa: E402

SID = "A009"
NEES_3SIGMA = 20.06


def restamped(passes, clocks):
    """Passes whose sensors in ``clocks`` ({id: (offset s, drift)}) log on their own clocks."""
    out = []
    for p in passes:
        t0 = p.nav.time_s[0]
        sensors = dict(p.sensors)
        for sid, (off, drift) in clocks.items():
            t = sensors[sid].time_s
            sensors[sid] = Series(t - off - drift * (t - t0), sensors[sid].b_nT)
        out.append(replace(p, sensors=sensors))
    return out


def clock_truth(p, off, drift, t_ref):
    """(offset s at the stamp t_ref, drift ppm) as the solver states them."""
    s = t_ref + p.sensor_lag_s
    return (s + off - drift * p.nav.time_s[0]) / (1 - drift) - s, 1e6 * drift / (1 - drift)


def evaluate(sol, truth, passes, clocks):
    pos, att, nees, bad = [], [], [], 0
    for s in sol.sensors:
        e = s.pose - truth.pose[truth.ids.index(s.sensor_id)]
        e[3:] = np.angle(np.exp(1j * e[3:]))
        pos.append(np.linalg.norm(e[:3]))
        att.append(np.degrees(np.abs(e[3:])).max())
        if np.all(np.isfinite(s.cov)):
            n = float(e @ np.linalg.solve(s.cov, e))
            nees.append(n)
            bad += n > NEES_3SIGMA and s.status == "ok"
    flags = {}
    for s in sol.sensors:
        if s.status != "ok":
            flags[s.status] = flags.get(s.status, 0) + 1
    z = []
    by_name = {p.name: p for p in passes}
    for c in sol.clocks:
        off, drift = clocks[c.sensors[0]]
        t_off, t_drift = clock_truth(by_name[c.pass_name], off, drift, c.reference_time_s)
        z.append(
            ((c.offset.value - t_off) / c.offset.sigma, (c.drift.value - t_drift) / c.drift.sigma)
        )
    return np.mean(pos), np.mean(att), np.mean(nees), bad, flags, np.array(z).reshape(-1, 2)


def part1(seeds):
    print(f"1. array24, L-L(5), seeds 1..{seeds}: mean over sensor-runs")
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    rows = {}
    for seed in range(1, seeds + 1):
        passes, truth, layout = simulate(sc, None, seed)
        rng = np.random.default_rng([seed, 14])
        every = {
            sid: (0.4 * rng.standard_normal(), 20e-6 * rng.standard_normal()) for sid in truth.ids
        }
        one = {SID: (0.4, 20e-6)}
        cases = {
            "shared": (passes, layout, {}),
            "one own": (restamped(passes, one), _declared(layout, one), one),
            "one undeclared": (restamped(passes, one), layout, one),
            "all own": (restamped(passes, every), _declared(layout, every), every),
        }
        for name, (data, lay, clocks) in cases.items():
            t = time.perf_counter()
            sol = solve_passes(data, SolveSettings(), lay)
            dt = time.perf_counter() - t
            rows.setdefault(name, []).append((*evaluate(sol, truth, data, clocks), dt))
    print(
        f"  {'case':<15} {'pos m':>7} {'att deg':>8} {'NEES':>6} {'out ok':>6} "
        f"{'clock z rms':>11} {'drift z rms':>11} {'time s':>7}  flags"
    )
    base = None
    for name, r in rows.items():
        pos, att = np.mean([x[0] for x in r]), np.mean([x[1] for x in r])
        base = base or (pos, att)
        z = np.concatenate([x[5] for x in r])
        flags = {}
        for x in r:
            for k, v in x[4].items():
                flags[k] = flags.get(k, 0) + v
        zc = f"{np.sqrt(np.mean(z[:, 0] ** 2)):.2f}" if len(z) else "-"
        zd = f"{np.sqrt(np.mean(z[:, 1] ** 2)):.2f}" if len(z) else "-"
        print(
            f"  {name:<15} {pos:7.4f} {att:8.4f} {np.mean([x[2] for x in r]):6.2f} "
            f"{sum(x[3] for x in r):6d} {zc:>11} {zd:>11} {np.mean([x[6] for x in r]):7.2f}  "
            f"{flags or ''}  (x{pos / base[0]:.2f} / x{att / base[1]:.2f} of shared)"
        )


def _declared(layout, clocks):
    return replace(layout, clock=[sid if sid in clocks else None for sid in layout.ids])


def part2():
    print("2. the joint NLP, 100 sensors, two passes, H-H(5)")
    passes, truth, layout = simulate(grid_scenario(10, 10), "H-H(5)", seed=1)
    obs = prepare(passes)
    own = replace(layout, clock=list(layout.ids))
    clocked = prepare(
        passes,
        sensor_clocks={(p.name, sid): (0.0, 0.0, 0.0) for p in passes for sid in layout.ids},
    )
    solve(obs, SolveSettings(), layout)  # warm: kernels compiled and loaded
    solve(clocked, SolveSettings(), own)
    times = {"no own clock": [], "every sensor own": []}
    for _ in range(3):
        for name, (o, lay) in (
            ("no own clock", (obs, layout)),
            ("every sensor own", (clocked, own)),
        ):
            t = time.perf_counter()
            sol = solve(o, SolveSettings(), lay)
            times[name].append(time.perf_counter() - t)
            if name == "every sensor own":
                n_clocks = len(sol.clocks)
    t0 = min(times["no own clock"])
    for name, ts in times.items():
        print(
            f"  {name:<18} best of 3 {min(ts):6.2f} s (x{min(ts) / t0:.2f})"
            + (f", {n_clocks} clock-passes" if name == "every sensor own" else "")
        )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    part1(args.seeds)
    part2()


if __name__ == "__main__":
    main()
