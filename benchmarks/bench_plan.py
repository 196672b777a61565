"""Survey planning (issue 4), printed, not asserted.

1. Planning a 100-sensor array (10 x 10 grid at 25 m, depths 20-40 m, layout sigma 5 m / 3 m,
   low-grade equipment, no area limit): the initial survey, then a follow-up for the 20 sensors
   with the largest predicted sigma, their covariance inflated 25 times (a poor first pass).
   Baseline in the same run: one Fisher prediction of the chosen lines with every sample (what
   evaluating one candidate design costs without the planner's coarse sums).
2. The closed loop on scenarios/array24.toml in its harbour (scenarios/array24-site.toml), for
   seeds 3-8: sensors short of the target after the first pass, against a plain north-south
   lawnmower of the same sailing time simulated and solved on the same array; the follow-up's
   coil-on length; the final consistency.

Run: ``python benchmarks/bench_plan.py`` (about four minutes on the 2-core machine).
"""

import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

import arraycal.fisher as fisher
from arraycal.api import simulate_to_dir, solve_dirs
from arraycal.arrays import grid_array
from arraycal.data import Layout
from arraycal.fisher import line_information, predict
from arraycal.io.passdir import write_layout
from arraycal.io.planfile import read_plan_config, write_plan
from arraycal.loop import closed_loop
from arraycal.plan import followup_plan, initial_plan, lawnmower
from arraycal.scenario import load_scenario
from arraycal.settings import GRADES, PlanSettings, Survey
from arraycal.simulate import nominal_layout

ROOT = Path(__file__).resolve().parents[1]


def grid_layout(nx, ny):
    sensors = grid_array(nx, ny, seed=7)
    pose = np.array([[s["x_m"], s["y_m"], s["z_m"], np.nan, np.nan, np.nan] for s in sensors])
    return Layout([s["id"] for s in sensors], pose, np.tile([5.0, 3.0], (len(sensors), 1)))


def planning_speed():
    layout, survey, settings = grid_layout(10, 10), Survey(noise=GRADES["low"]), PlanSettings()
    t0 = time.perf_counter()
    first = initial_plan(layout, survey, None, settings=settings)
    t_initial = time.perf_counter() - t0
    worst = np.argsort(first.prediction.sigma_position_m)[-20:]
    solved = {
        sid: (
            np.nan_to_num(layout.pose[k]),
            first.prediction.cov[k] * (25.0 if k in worst else 1.0),
            "weak" if k in worst else "ok",
        )
        for k, sid in enumerate(layout.ids)
    }
    t0 = time.perf_counter()
    follow = followup_plan(layout, solved, survey, None, settings=settings)
    t_follow = time.perf_counter() - t0
    old = fisher.STEPS_PER_DEPTH
    fisher.STEPS_PER_DEPTH = 10_000
    t0 = time.perf_counter()
    predict(
        line_information([ln.xy for ln in first.lines], layout.ids, layout.pose, survey), layout
    )
    t_full = time.perf_counter() - t0
    fisher.STEPS_PER_DEPTH = old
    print("1. planning 100 sensors (target: under 30 s each)")
    print(
        f"   initial : {t_initial:6.1f} s  {len(first.lines)} lines, "
        f"{first.coil_on_length_m:.0f} m coil-on, {first.sailing_time_s / 60:.0f} min, "
        f"{len(first.missing)} sensors predicted short"
    )
    print(
        f"   follow-up: {t_follow:6.1f} s  {len(follow.lines)} lines for 20 weak sensors, "
        f"{follow.coil_on_length_m:.0f} m coil-on, {len(follow.missing)} still short"
    )
    print(
        f"   baseline : {t_full:6.1f} s  one prediction of the chosen lines with every sample; "
        f"initial planning = {t_initial / t_full:.1f} such predictions"
    )
    for spacing in (10.0, 12.5, 15.0, 20.0):
        m = lawnmower(layout, survey, None, spacing_m=spacing, heading_deg=0.0, settings=settings)
        print(
            f"   lawnmower N-S {spacing:4.1f} m: {m.sailing_time_s / 60:5.0f} min, "
            f"{len(m.missing)} sensors predicted short"
        )


def lawnmower_same_time(layout, config, seconds):
    """The north-south lawnmower whose sailing time is closest to ``seconds``."""
    mowers = [
        lawnmower(
            layout,
            config.survey,
            config.area,
            spacing_m=s,
            heading_deg=0.0,
            settings=config.settings,
        )
        for s in np.arange(10.0, 60.0, 0.5)
    ]
    return min(mowers, key=lambda m: abs(m.sailing_time_s - seconds))


def closed_loops(seeds):
    scen, site = ROOT / "scenarios" / "array24.toml", ROOT / "scenarios" / "array24-site.toml"
    config = read_plan_config(site)
    print("\n2. closed loop, array24 in its harbour (first pass limited to 20 min)")
    print(
        "   seed | first pass: min, short after solve | lawnmower same time: min, short | "
        "follow-up coil-on % | final: meet, within 3 sigma, mean NEES | wall"
    )
    for seed in seeds:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            r = closed_loop(scen, site, Path(tmp) / "loop", seed=seed)
            wall = time.perf_counter() - t0
            layout = nominal_layout(load_scenario(scen), None, seed)
            mower = lawnmower_same_time(layout, config, r.first_plan.sailing_time_s)
            mdir = Path(tmp) / "mower"
            mdir.mkdir()
            write_plan(mower, mdir, config, {})
            write_layout(layout, mdir / "layout.csv")
            passes = simulate_to_dir(
                scen,
                mdir / "day1",
                config=None,
                seed=seed,
                plan_path=mdir / "plan.csv",
                pass_name="pass1",
                noise_seed=1,
            )
            sol = solve_dirs(passes, mdir / "solution", mdir / "layout.csv")
            target = config.settings.target
            short = sum(
                not (target.meets(x.sigma_position_m, x.sigma_attitude_deg) and x.status == "ok")
                for x in sol.sensors
            )
            print(
                f"   {seed:4d} | {r.first_plan.sailing_time_s / 60:5.1f} min, "
                f"{len(r.first_short):2d} short"
                f"{'':>10}| {mower.sailing_time_s / 60:5.1f} min, {short:2d} short{'':>10}| "
                f"{100 * r.coil_on_ratio:5.0f} %{'':>12}| {r.meet_target}/24, "
                f"{r.within_3_sigma}/24, {r.mean_nees:.2f}{'':>12}| {wall:.0f} s"
            )


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    planning_speed()
    seeds = [int(a) for a in sys.argv[1:]] or list(range(3, 9))
    closed_loops(seeds)
