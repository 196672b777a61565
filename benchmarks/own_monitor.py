"""How many sensors an array needs to be its own monitor (issue 13): printed, not asserted.

The realism24 survey (``scenarios/realism24.toml``: two days of 40 m lawnmowers over the 24
sensors of array24) is simulated once per seed; arrays of K of its sensors (evenly spread over
the grid, and, for the small ones, K neighbours side by side) are solved from the same data
with the monitor and without it (``solve_passes``, passes in memory). Printed per K: the mean
position and largest-angle errors, the mean NEES (6 dof), the sensors outside 3 sigma with
status ok, the statuses, and the ratio of the errors without and with the monitor.

Run: ``python benchmarks/own_monitor.py [--seeds 3] [--sizes 2 3 4 6 12 24]`` (a few minutes).
"""

import argparse
import dataclasses
import time
import warnings
from pathlib import Path

import numpy as np

from arraycal.data import Layout
from arraycal.rounds import solve_passes
from arraycal.scenario import load_scenario
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
OUT3 = 20.06  # chi-square(6) 99.73 %


def subset(passes, layout, ids):
    keep = [layout.ids.index(s) for s in ids]
    lay = Layout(list(ids), layout.pose[keep], layout.sigma_hz_m[keep])
    out = [dataclasses.replace(p, sensors={s: p.sensors[s] for s in ids}) for p in passes]
    return out, lay


def score(sol, truth):
    at = dict(zip(truth.ids, truth.pose))
    rows = []
    for s in sol.sensors:
        d = s.pose - at[s.sensor_id]
        d[3:] = (d[3:] + np.pi) % (2 * np.pi) - np.pi
        nees = float(d @ np.linalg.solve(s.cov, d)) if np.all(np.isfinite(s.cov)) else np.nan
        rows.append((np.linalg.norm(d[:3]), np.degrees(np.abs(d[3:]).max()), nees, s.status))
    return rows


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--sizes", type=int, nargs="*", default=[2, 3, 4, 6, 12, 24])
    args = ap.parse_args()
    sc = load_scenario(ROOT / "scenarios" / "realism24.toml")
    layouts = {}
    results = {}
    t0 = time.time()
    for seed in range(args.seeds):
        passes, truth, layout = simulate(sc, seed=seed, noise_seed=1)
        ids = list(layout.ids)
        for k in args.sizes:
            arrays = {"spread": ids[:: max(1, len(ids) // k)][:k]}
            if k <= 6:
                arrays["together"] = ids[:k]
            for how, chosen in arrays.items():
                sub, lay = subset(passes, layout, chosen)
                layouts[(k, how)] = chosen
                for mon in (True, False):
                    ps = sub if mon else [dataclasses.replace(p, monitor=None) for p in sub]
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        sol = solve_passes(ps, None, lay)
                    results.setdefault((k, how, mon), []).extend(score(sol, truth))
    print(
        f"realism24, seeds 0-{args.seeds - 1}; arrays of K of its sensors "
        f"({time.time() - t0:.0f} s)"
    )
    print(
        f"{'K':>3} {'array':8} {'monitor':7} {'e_s mean':>8} {'e_o mean':>8} {'NEES':>6} "
        f"{'out3s':>5} {'ratio':>5}  statuses"
    )
    for (k, how, mon), rows in sorted(
        results.items(), key=lambda kv: (kv[0][0], kv[0][1], not kv[0][2])
    ):
        e = np.array([r[0] for r in rows])
        o = np.array([r[1] for r in rows])
        nees = np.array([r[2] for r in rows])
        out = sum(1 for r in rows if r[3] == "ok" and r[2] > OUT3)
        st = {}
        for r in rows:
            st[r[3]] = st.get(r[3], 0) + 1
        ratio = ""
        if not mon:
            ref = np.mean([r[0] for r in results[(k, how, True)]])
            ratio = f"{e.mean() / ref:5.2f}"
        print(
            f"{k:3d} {how:8} {'yes' if mon else 'no':7} {e.mean():8.3f} {o.mean():8.3f} "
            f"{np.nanmean(nees):6.2f} {out:5d} {ratio:>5}  "
            + " ".join(f"{s} {n}" for s, n in sorted(st.items()))
        )


if __name__ == "__main__":
    main()
