"""Line by line against two passes (issue 19), printed, not asserted.

1. The demo's array (scenarios/array24.toml in its harbour, scenarios/array24-site.toml), for
   each seed:
   - **two passes**, today's loop (``arraycal.closed_loop``, as ``arraycal demo`` runs it): the
     first pass planned from the layout within the 20-minute window, sailed, solved; the
     follow-up planned from that solution, sailed, both solved together;
   - **line by line**, ``arraycal watch``'s update (``arraycal.nextline``): the initial design
     from the layout within the plan file's window (as the two passes' first day, its designs
     judged by the joint bound), then after every line the passes so far solved (warm from the
     last update) and the rest re-planned judged within the pass (``arraycal.liveplan``: every
     sensor's information that of the lines sailed, pooled on the shared parameters and agreed
     with the solve; the design's lines left that still serve a sensor short, as designed and in
     its order, then follow-up lines where they fall short), the next line the first of the
     plan, until the solve has every sensor ``ok`` inside the target (the stop is the solve's,
     not a prediction's). One outing, the lines after the design with no budget (the plan file's
     20-minute window would split it over days; whether it fits the window is printed).
     ``--window``: each day keeps to the window, as the two passes do, and when it is spent with
     sensors short the next day goes on line by line, its pass solved with the day before (see
     benchmarks/README.md: not measured). The simulator sails a day's lines chosen so far as one
     pass (the same array, ``--seed``, and the day's noise seed, as ``closed_loop``'s days)
     drawn as a growing day (``simulate``'s ``day_s``): every line's data are drawn once and
     kept as the next lines are added (the pass's navigation biases those of ``closed_loop``'s
     pass of that day and seed; the fluctuation's drift over the plan file's window from the
     day's start, which the monitor sees as the sensors do). ``--redraw``: the earlier
     benchmark's draw, each step's pass drawn at once (the noise of the day's lines before it
     drawn anew at every step).
   Sailing time is counted the planner's way for both (``results.sailing_time_s``: coil-on
   lines at the survey speed, a turn and settle per line, transits routed around the keep-out
   zone), from the first line's start to the last line's end. Printed per seed: lines, coil-on
   and total sailing time, the sensors inside the target, the mean NEES of the final solve (6
   for honest sigmas) and the true errors within 3 sigma; the ratio line by line / two passes.
2. The re-solve and re-plan after one line (``nextline.update``, warm-started), timed: every
   update of part 1 (24 sensors), and for a 100-sensor array (10 x 10 grid at 25 m, depths
   20-40 m) under 10 north-south lines: the update after line 6 warm from the update after
   line 5 (its plan the lines left of line 5's, as ``watch`` carries them), and that update
   after line 5 itself, cold (no update before it, no plan carried: every sensor searched, and
   the plan topped up from nothing, as an update tops up once the lines carried are all sailed
   with sensors still short).

Run: ``python benchmarks/adaptive.py --seeds 3`` (about 15 s a seed, plus half a minute for the
100 sensors, on the 2-core machine); ``--skip-100`` leaves part 2's large array out; ``--first
13`` starts at seed 13 (seeds 3-12 are those the planner's choices were judged on: 13 on is a
fresh set).
"""

import argparse
import dataclasses
import tempfile
import time
import tomllib
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from arraycal.arrays import grid_array, grid_lines, line_pass
from arraycal.data import Layout
from arraycal.geometry import PlanLine
from arraycal.io.planfile import read_plan_config
from arraycal.live import cut_pass
from arraycal.loop import check, closed_loop
from arraycal.nextline import plan_next, unsailed, update
from arraycal.results import path_length_m, sailing_time_s
from arraycal.scenario import _merge, load_scenario, pass_plan, scenario_from_dict
from arraycal.settings import SolveSettings
from arraycal.simulate import nominal_layout, simulate

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "scenarios" / "array24.toml"
SITE = ROOT / "scenarios" / "array24-site.toml"
MAX_LINES = 40
MAX_DAYS = 3


def sail(scenario, lines, survey, *, seed, day, day_s):
    """The pass the boat sails on ``day`` over ``lines`` (PlanLine list), simulated (the same
    array every day, that day's noise: as ``closed_loop`` sails its days); and the truth.
    ``day_s``: the pass drawn as a growing day of that length (s; the lines before keep their
    data), None: drawn at once."""
    table = line_pass(f"pass{day}", [ln.xy for ln in lines], survey.speed_mps, off_s=20.0)
    s = dataclasses.replace(scenario, passes=[pass_plan(table)])
    passes, truth, _ = simulate(s, None, seed, day, day_s=day_s)
    return passes[0], truth


def sailing(lines, area, survey, settings):
    """(coil-on s, total sailing s) of ``lines`` sailed in order, transits routed."""
    if not lines:
        return 0.0, 0.0
    transits = [area.route(a.end, b.start) for a, b in zip(lines[:-1], lines[1:])]
    total = sailing_time_s(lines, path_length_m(transits), survey, settings)
    return sum(ln.length_m for ln in lines) / survey.speed_mps, total


def line_by_line(seed, *, window=False, redraw=False):
    """The closed loop line by line on the demo's array; returns a dict of its figures.

    With ``window`` each day's sailing keeps to the plan file's budget (the 20-minute window,
    as the two passes do): when it is spent with sensors short, the next day goes on line by
    line (its pass solved with the days before). Without, one outing, no budget. With
    ``redraw`` each step's pass is drawn at once (the earlier benchmark's)."""
    scenario = load_scenario(SCENARIO)
    config = read_plan_config(SITE)
    survey, area = config.survey, config.area
    plan_settings = config.settings if window else replace(config.settings, budget_s=None)
    target = plan_settings.target
    settings = SolveSettings(
        target_position_m=target.position_m, target_attitude_deg=target.attitude_deg
    )
    layout = nominal_layout(scenario, None, seed)
    kwargs = {"survey": survey, "area": area, "plan_settings": plan_settings}
    # the initial design within the plan file's window, as the two passes' first day (and
    # ``watch``) plan it; the lines after it take no budget (one outing) unless ``window``
    u = plan_next(layout, None, **dict(kwargs, plan_settings=config.settings))
    days, lines, times, truth, before, p = [], [], [], None, [], None
    while sum(len(d) for d in days) + len(lines) < MAX_LINES:
        if u.next_line is None:
            if u.done or not lines or len(days) == MAX_DAYS - 1:
                break
            days.append(lines)  # the window is spent: the next day, from this solution
            before, lines = before + [p], []
            u = plan_next(layout, u.solution, **kwargs)
            continue
        n = u.next_line
        lines.append(PlanLine(f"W{len(lines) + 1:02d}", n.start, n.end, " ".join(n.serves)))
        day_s = None if redraw else config.settings.budget_s
        p, truth = sail(scenario, lines, survey, seed=seed, day=len(days) + 1, day_s=day_s)
        u = update(
            before + [p],
            layout,
            settings=settings,
            previous=u.solution,
            boat=lines[-1].end,
            spent_s=sailing(lines, area, survey, plan_settings)[1],
            intended=unsailed(u.intended, lines[-1:]),
            **kwargs,
        )
        times.append((u.solve_s, u.plan_s))
    days.append(lines)
    on, total = (sum(x) for x in zip(*(sailing(d, area, survey, plan_settings) for d in days)))
    truth_layout = Layout(truth.ids, truth.pose, np.full((len(truth.ids), 2), np.nan))
    final = check(u.solution, truth_layout, target)
    return {
        "lines": sum(len(d) for d in days),
        "days": len(days),
        "coil_on_s": on,
        "total_s": total,
        "done": u.done,
        "meets": sum(r.meets for r in final),
        "within_3_sigma": sum(r.within_3_sigma for r in final),
        "nees": float(np.nanmean([r.nees for r in final])),
        "sensors": len(final),
        "update_s": times,
        "why": u.why_none,
    }


def two_passes(seed, out):
    """Today's loop (``closed_loop``) on the same array; returns a dict of its figures."""
    r = closed_loop(SCENARIO, SITE, out, seed=seed)
    survey = read_plan_config(SITE).survey
    on = (r.first_plan.coil_on_length_m + r.followup_plan.coil_on_length_m) / survey.speed_mps
    return {
        "lines": r.first_plan.lines + r.followup_plan.lines,
        "days": 1 + bool(r.followup_plan.lines),
        "coil_on_s": on,
        "total_s": r.first_plan.sailing_time_s + r.followup_plan.sailing_time_s,
        "done": r.meet_target == len(r.final),
        "meets": r.meet_target,
        "within_3_sigma": r.within_3_sigma,
        "nees": r.mean_nees,
        "sensors": len(r.final),
    }


def row(name, f):
    return (
        f"  {name:<13} {f['days']} day(s) {f['lines']:>3} lines  coil-on "
        f"{f['coil_on_s'] / 60:5.1f} min  total {f['total_s'] / 60:5.1f} min  inside target "
        f"{f['meets']:>2}/{f['sensors']}  "
        f"within 3 sigma {f['within_3_sigma']:>2}/{f['sensors']}  mean NEES {f['nees']:4.1f}"
    )


def large_array_update():
    """Seconds (solve, plan) of two updates for 100 sensors: after line 5 of 10 cold (no
    update before it: every sensor searched, and no plan carried, so the plan is topped up from
    none), and after line 6 warm from it."""
    base = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
    table = line_pass("pass1", grid_lines(10, 10, along="y"))
    data = _merge(base, {"sensors": grid_array(10, 10, seed=7), "passes": [table]})
    scenario = scenario_from_dict(data, ROOT / "scenarios" / "paper.toml")
    passes, _, layout = simulate(scenario, None, 3, 1)
    config = read_plan_config(SITE)
    plan_settings = dataclasses.replace(config.settings, budget_s=None)
    kwargs = {"survey": config.survey, "area": None, "plan_settings": plan_settings}
    settings = SolveSettings(target_position_m=0.05, target_attitude_deg=0.2)
    p = passes[0]
    on = p.nav.current_A != 0
    ends = p.nav.time_s[np.flatnonzero(on[:-1] & ~on[1:])]
    before = update([cut_pass(p, ends[4] + 5.0)], layout, settings=settings, **kwargs)
    after = update(
        [cut_pass(p, ends[5] + 5.0)],
        layout,
        settings=settings,
        previous=before.solution,
        intended=unsailed(before.intended, [grid_lines(10, 10, along="y")[5]]),
        **kwargs,
    )
    return (before.solve_s, before.plan_s), (after.solve_s, after.plan_s)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3, help="how many seeds, from --first on")
    ap.add_argument(
        "--first",
        type=int,
        default=3,
        help="the first seed (3, the demo's; seeds 3-12 are those the planner was tuned on, "
        "13 on a fresh set)",
    )
    ap.add_argument("--skip-100", action="store_true", help="leave the 100-sensor timing out")
    ap.add_argument(
        "--window",
        action="store_true",
        help="line by line within the plan file's window a day (default: one outing, no budget)",
    )
    ap.add_argument(
        "--redraw",
        action="store_true",
        help="each step's pass drawn at once (the earlier benchmark's: the noise of the lines "
        "before redrawn at every step)",
    )
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    window = read_plan_config(SITE).settings.budget_s
    ratios, updates = [], []
    print("1. the demo's array: line by line (watch's planner) against two passes")
    with tempfile.TemporaryDirectory() as tmp:
        for seed in range(args.first, args.first + args.seeds):
            t0 = time.perf_counter()
            a = line_by_line(seed, window=args.window, redraw=args.redraw)
            b = two_passes(seed, Path(tmp) / f"loop{seed}")
            ratios.append(a["total_s"] / b["total_s"])
            updates += a["update_s"]
            print(f"seed {seed} ({time.perf_counter() - t0:.0f} s)")
            print(row("two passes", b) + ("" if b["done"] else "  (not every sensor inside)"))
            print(
                row("line by line", a)
                + ("" if a["done"] else f"  (stopped: {a['why']})")
                + (
                    f"  ({'fits' if a['total_s'] <= window else 'over'} the "
                    f"{window / 60:.0f}-min window)"
                    if not args.window
                    else ""
                )
            )
            print(
                f"  line by line / two passes: total {ratios[-1]:.2f}, coil-on "
                f"{a['coil_on_s'] / b['coil_on_s']:.2f}"
            )
    print(
        f"total sailing, line by line over two passes: mean {np.mean(ratios):.2f}, "
        f"worst {np.max(ratios):.2f} over {len(ratios)} seeds (target: at most 0.85)"
    )
    print("2. re-solve and re-plan after a line (nextline.update, warm-started)")
    t = np.array(updates)
    total = t.sum(axis=1)
    print(
        f"  24 sensors, over {len(t)} updates: solve median {np.median(t[:, 0]):.2f} s (max "
        f"{t[:, 0].max():.2f}), plan median {np.median(t[:, 1]):.2f} s (max {t[:, 1].max():.2f}),"
        f" both median {np.median(total):.2f} s (max {total.max():.2f}; the first, cold: "
        f"{total[0]:.2f}); target: at most 2 s"
    )
    if not args.skip_100:
        cold, warm = large_array_update()
        print(
            f"  100 sensors, after line 6 of 10: solve {warm[0]:.1f} s + plan {warm[1]:.1f} s = "
            f"{sum(warm):.1f} s (target: at most 10 s); the update after line 5, cold (every "
            f"sensor searched, the plan topped up from none carried): solve {cold[0]:.1f} s + "
            f"plan {cold[1]:.1f} s = {sum(cold):.1f} s"
        )


if __name__ == "__main__":
    main()
