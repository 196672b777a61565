"""Are the shared parameters' sigmas honest? A Monte Carlo, printed, not asserted.

The demo's array (scenarios/array24.toml: 24 sensors, 6 x 4 grid at 25 m, depths 20-40 m, its
10 crossing lines, L-L(5) gear) simulated in memory (``arraycal.simulate``: the paper's error
model, navigation biases drawn at plus or minus their prior sigma) and solved as
``arraycal solve`` does (``arraycal.rounds.solve_passes`` with the nominal layout), once a
seed, no planning. Printed over the seeds, per shared parameter (the pass's heading, pitch and
roll biases, the coil moment scale, the clock offset): the rms of (estimate - truth) / sigma (1
for honest sigmas; its 95 % band for that many values beside it) and the rms of the error and
of the sigma; then the mean NEES of the sensors' 6-dof poses (6 for honest covariances, its
95 % band beside it) and the rms of each pose component's error over its sigma.

``--twin`` switches one part of the simulator's world off, to find what the sigmas miss
(the estimator is told: the noise figures it reads are the simulator's):

- ``nav-noise-off``: no navigation noise (position, heading, attitude);
- ``nav-attitude-off``: no navigation heading/pitch/roll noise (position noise kept);
- ``nav-position-off``: no navigation position noise (attitude noise kept);
- ``fluctuation-off``: a constant geomagnetic field (no drift, no random part);
  ``fluctuation-random-off``, ``fluctuation-drift-off``: one of the two parts off;
- ``monitor-noise-off``: a monitor without noise;
- ``sensor-errors-off``: no scale, non-orthogonality or linearity errors;
- ``gaussian-bias``: the navigation biases drawn Gaussian (of the prior's sigma);
- ``motion-off``: the coil's sway and attitude sines off (it sails straight, level).

``--no-fluctuation-stage`` solves with ``SolveSettings(fluctuation=False)`` (each background
the sensor's mean coil-off reading, the monitor's record as it is).

    python benchmarks/bias_honesty.py [--seeds 40] [--workers 1] [--twin nav-noise-off]

About 3 s a seed on one core of the 2-core machine.
"""

import argparse
import dataclasses
import multiprocessing
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
from scipy.stats import chi2

from arraycal.data import Layout
from arraycal.frames import angle_diff_deg
from arraycal.rounds import solve_passes
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "array24.toml"
TWINS = (
    "nav-noise-off",
    "nav-attitude-off",
    "nav-position-off",
    "fluctuation-off",
    "fluctuation-random-off",
    "fluctuation-drift-off",
    "monitor-noise-off",
    "sensor-errors-off",
    "gaussian-bias",
    "motion-off",
)
POSE = ("x", "y", "z", "heading", "pitch", "roll")
NAMES = ("heading_bias", "pitch_bias", "roll_bias", "moment_scale", "time_offset")


def twin_scenario(scenario, twin):
    """The scenario and its configuration with ``twin`` (one of TWINS, or None) switched off."""
    cfg = scenario.config(None)
    if twin is None:
        return scenario, cfg
    nav, mag = cfg.nav, cfg.mag
    if twin in ("nav-noise-off", "nav-attitude-off"):
        nav = dataclasses.replace(nav, heading_noise_deg=0.0, attitude_noise_deg=0.0)
    if twin in ("nav-noise-off", "nav-position-off"):
        nav = dataclasses.replace(nav, position_noise_m=0.0)
    if twin == "sensor-errors-off":
        mag = dataclasses.replace(mag, scale_rel=0.0, orthogonality_deg=0.0, linearity_rel=0.0)
    if twin == "fluctuation-off":
        scenario = dataclasses.replace(
            scenario, random_nT=0.0, drift_start_nT=(0.0, 0.0), drift_end_nT=(0.0, 0.0)
        )
    if twin == "fluctuation-random-off":
        scenario = dataclasses.replace(scenario, random_nT=0.0)
    if twin == "fluctuation-drift-off":
        scenario = dataclasses.replace(scenario, drift_start_nT=(0.0, 0.0), drift_end_nT=(0.0, 0.0))
    if twin == "monitor-noise-off":
        scenario = dataclasses.replace(scenario, monitor_noise_nT=0.0)
    if twin == "gaussian-bias":
        scenario = dataclasses.replace(scenario, bias_distribution="gaussian")
    if twin == "motion-off":
        still = {"offset_sines": (), "heading_sines": (), "pitch_sines": (), "roll_sines": ()}
        passes = [
            dataclasses.replace(p, legs=tuple(dataclasses.replace(leg, **still) for leg in p.legs))
            for p in scenario.passes
        ]
        scenario = dataclasses.replace(scenario, passes=passes)
    return scenario, dataclasses.replace(cfg, nav=nav, mag=mag)


def run(seed, twin=None, stage=True):
    """One simulate + solve: per shared parameter (estimate - truth, sigma) lists, and the
    sensors' NEES."""
    warnings.simplefilter("ignore")
    scenario, cfg = twin_scenario(load_scenario(SCENARIO), twin)
    t0 = time.perf_counter()
    passes, truth, layout = simulate(scenario, cfg, seed)
    sol = solve_passes(passes, SolveSettings(fluctuation=stage), layout)
    out = {n: [] for n in NAMES}
    for p in sol.passes:
        bias = np.degrees(truth.nav_bias_rad[p.pass_name])
        for name, q, true in zip(NAMES, p.parameters[:3], bias):
            if q.estimated:
                out[name].append((q.value - true, q.sigma))
        tau = p.time_offset
        if tau.estimated:
            out["time_offset"].append((tau.value - scenario.clock_offset_s, tau.sigma))
    m = sol.moment_scale
    if m is not None and m.estimated:
        out["moment_scale"].append((m.value - (truth.moment_scale - 1.0), m.sigma))
    index = Layout(truth.ids, truth.pose, np.full((len(truth.ids), 2), np.nan)).index()
    nees, comp = [], []
    for s in sol.sensors:
        if not np.all(np.isfinite(s.cov)):
            continue
        true = truth.pose[index[s.sensor_id]]
        da = np.radians(angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(true[3:])))
        err = np.concatenate([s.pose[:3] - true[:3], da])
        nees.append(float(err @ np.linalg.solve(s.cov, err)))
        comp.append(err / np.sqrt(np.diag(s.cov)))
    return out, nees, time.perf_counter() - t0, comp


def band(n, dof=1):
    """95 % band of the rms of n standard normals (dof 1) or the mean of n chi-square(dof)."""
    lo, hi = chi2.ppf([0.025, 0.975], n * dof) / n
    return (np.sqrt(lo), np.sqrt(hi)) if dof == 1 else (lo, hi)


def report(results, title):
    print(title)
    print(
        f"  {'parameter':<14} {'n':>4} {'rms(err/sigma)':>15} {'95% band':>13}"
        f" {'rms err':>10} {'rms sigma':>10}"
    )
    for name in NAMES:
        pairs = np.array([e for r in results for e in r[0][name]])
        if not pairs.size:
            continue
        z = pairs[:, 0] / pairs[:, 1]
        lo, hi = band(len(z))
        unit = "s" if name == "time_offset" else ("rel" if name == "moment_scale" else "deg")
        print(
            f"  {name:<14} {len(z):4d} {np.sqrt(np.mean(z**2)):15.2f} {lo:6.2f}-{hi:<6.2f}"
            f" {np.sqrt(np.mean(pairs[:, 0] ** 2)):10.4g}"
            f" {np.sqrt(np.mean(pairs[:, 1] ** 2)):10.4g} {unit}"
        )
    nees = np.array([v for r in results for v in r[1]])
    per_run = [np.mean(r[1]) for r in results]
    lo, hi = band(len(nees), 6)
    print(
        f"  sensor NEES: mean {nees.mean():.2f} over {len(nees)} sensor-runs (6 honest; 95 % band"
        f" {lo:.2f}-{hi:.2f} were they independent), per seed {min(per_run):.1f}-"
        f"{max(per_run):.1f}; solve time {sum(r[2] for r in results):.0f} s"
    )
    z = np.array([c for r in results for c in r[3]])
    each = " ".join(f"{n} {v:.2f}" for n, v in zip(POSE, np.sqrt(np.mean(z**2, axis=0))))
    print(f"  sensors' rms(err/sigma) per pose component: {each}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seeds", type=int, default=40, help="seeds 0..N-1 (default 40)")
    ap.add_argument("--workers", type=int, default=1, help="processes, at most 2 (default 1)")
    ap.add_argument("--twin", default=None, help=f"one of {', '.join(TWINS)}, comma-separated")
    ap.add_argument(
        "--no-fluctuation-stage",
        action="store_true",
        help="solve with the fluctuation stage off (each background its coil-off mean)",
    )
    a = ap.parse_args()
    twins = [None] if a.twin is None else [None if t == "none" else t for t in a.twin.split(",")]
    for t in twins:
        if t is not None and t not in TWINS:
            ap.error(f"unknown twin {t!r}")
    workers = max(1, min(a.workers, 2))
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=ctx) as pool:
        for t in twins:
            stage = [not a.no_fluctuation_stage] * a.seeds
            results = list(pool.map(run, range(a.seeds), [t] * a.seeds, stage))
            what = ", fluctuation stage off" if a.no_fluctuation_stage else ""
            report(results, f"{SCENARIO.name}, seeds 0-{a.seeds - 1}, twin: {t or 'none'}{what}")


if __name__ == "__main__":
    main()
