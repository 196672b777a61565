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
   (21 unknowns per block in place of 20, 200 clock unknowns): the cost of the clocks.
3. What separates a sensor's own clock from its position along the lines: A009 of the array
   (seed 1) declared ``own`` under several survey geometries (the array's lines kept or thinned,
   turned one way, the coil's motion smoothed away, speeds changed), with the simulator's
   geomagnetic fluctuation (new every sample interval: its time signature against the
   monitor's tells the clock too) and on a quiet day (none; real fluctuations change little
   within a sample interval): its clock's sigma, its position sigma and status, and its
   position sigma with its clock known (on the navigation's clock, the pass's offset held at
   zero).

Run: ``python benchmarks/clocks.py [--seeds 5] [--parts 1,2,3]`` (about four minutes on the
2-core machine).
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


def _legs(keep=lambda leg: True, one_way=False, smooth=False, speeds=None):
    """A leg function for ``_geometry``: coil-on legs kept where ``keep``, turned to run north
    or east where ``one_way``, without the coil's motion where ``smooth``, and sailed at
    ``speeds`` (m/s, in turn) where given."""
    count = [0]

    def modify(leg):
        if not leg.coil_on:
            return leg
        if not keep(leg):
            return None
        if smooth:
            leg = replace(
                leg,
                speed_jitter_mps=0.0,
                offset_sines=(),
                heading_sines=(),
                pitch_sines=(),
                roll_sines=(),
            )
        d = np.subtract(leg.end_m, leg.start_m)
        if one_way and (d[1] < -1e-9 or d[0] < -1e-9):
            leg = replace(leg, start_m=leg.end_m, end_m=leg.start_m)
        if speeds:
            v = speeds[count[0] % len(speeds)]
            count[0] += 1
            leg = replace(leg, duration_s=float(np.hypot(d[0], d[1])) / v)
        return leg

    return modify


def _geometry(sc, modify):
    passes = []
    for p in sc.passes:
        legs, out = list(p.legs), []
        for leg in legs:
            new = modify(leg)
            if new is None:
                if out and not out[-1].coil_on:  # the coil-off leg before it goes too
                    out.pop()
                continue
            out.append(new)
        passes.append(replace(p, legs=tuple(out)))
    return replace(sc, passes=passes)


def part3():
    print(
        f"3. {SID} on its own clock (0.4 s late, 20 ppm) under several geometries, array24 seed 1"
    )

    def north_south(leg):
        return abs(leg.end_m[0] - leg.start_m[0]) < 1.0

    cases = {
        "as sailed: crossing lines, both ways": _legs(),
        "north-south lines only, both ways": _legs(north_south),
        "north-south, all northbound": _legs(north_south, one_way=True),
        "north-south, northbound, smooth coil": _legs(north_south, one_way=True, smooth=True),
        "crossing, all north- or eastbound, smooth": _legs(one_way=True, smooth=True),
        "N-S northbound smooth, 1.5 / 2.5 m/s": _legs(
            north_south, one_way=True, smooth=True, speeds=(1.5, 2.5)
        ),
    }
    sc0 = load_scenario(ROOT / "scenarios" / "array24.toml")
    print(
        "  the simulator's fluctuation (new every 0.2 s, +-5 nT) | a quiet day (none); "
        "clock known: on the navigation's clock, the pass's offset held at zero"
    )
    print(
        f"  {'geometry':<42} {'clock':>8} {'position':>9} {'status':<7}| {'clock':>8} "
        f"{'position':>9} {'status':<7}| {'clock known':>11}"
    )
    for name, modify in cases.items():
        row, known_sigma = [], None
        for quiet in (False, True):
            sc = _geometry(sc0, modify)
            sc = replace(sc, random_nT=0.0) if quiet else sc
            passes, truth, layout = simulate(sc, None, 1)
            if quiet:
                known = [replace(p, noise=replace(p.noise, time_offset_s=0.0)) for p in passes]
                known_sigma = solve_passes(known, SolveSettings(), layout).by_id()[SID]
            one = {SID: (0.4, 20e-6)}
            sol = solve_passes(restamped(passes, one), SolveSettings(), _declared(layout, one))
            s, (c,) = sol.by_id()[SID], sol.clocks
            row.append(f"{1e3 * c.offset.sigma:6.1f} ms {s.sigma_position_m:7.3f} m {s.status:<7}")
        print(f"  {name:<42} {row[0]}| {row[1]}| {known_sigma.sigma_position_m:9.3f} m")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--parts", default="1,2,3")
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    parts = {int(p) for p in args.parts.split(",")}
    if 1 in parts:
        part1(args.seeds)
    if 2 in parts:
        part2()
    if 3 in parts:
        part3()


if __name__ == "__main__":
    main()
