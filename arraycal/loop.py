"""The closed loop, as a crew would run it with the command line, on a simulated array:

plan the first pass from the nominal layout -> sail it (simulate) -> solve -> plan the
follow-up from that solution -> sail it -> solve both passes together; then compare with the
truth. Every step reads and writes the contract's files, exactly as ``arraycal plan``,
``arraycal simulate --plan`` and ``arraycal solve`` do.
"""

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .api import plan_to_dir, simulate_to_dir, solve_dirs
from .estimate import SolveSettings
from .frames import angle_diff_deg
from .io.atomic import prepare_output_dir, removed_on_failure, write_text
from .io.passdir import read_layout, write_layout
from .io.planfile import read_plan_config
from .io.solution import json_safe
from .scenario import load_scenario
from .simulate import nominal_layout


@dataclass
class LoopResult:
    summary: dict
    table: list  # per sensor rows (dicts)


@removed_on_failure()
def closed_loop(scenario_path, plan_config, out, config=None, seed=0, progress=None, report=False):
    """Run the loop into ``out`` (see the module docstring); returns a ``LoopResult`` and writes
    ``out/loop.json``. ``progress(step, total)`` is told as each of the seven steps ends. With
    ``report``, the two plans and the final solution get their report.html."""
    scenario = load_scenario(scenario_path)
    out = prepare_output_dir(out, [scenario_path, plan_config])
    steps = iter(range(1, 8))

    def tick():
        if progress:
            progress(next(steps), 7)

    layout_path = out / "layout.csv"
    write_layout(
        nominal_layout(scenario, config, seed),
        layout_path,
        [f"nominal layout of {Path(scenario_path).name}, seed {seed}: what the crew believes"],
    )
    plan1, sum1 = plan_to_dir(layout_path, out / "plan1", plan_config, report=report)
    tick()
    day1 = simulate_to_dir(
        scenario_path, out / "day1", config, seed, out / "plan1" / "plan.csv", "pass1", 1
    )
    tick()
    settings = SolveSettings()
    area = read_plan_config(plan_config).area
    sol1 = solve_dirs(day1, out / "solution1", layout_path, settings, area=area)
    tick()
    plan2, sum2 = plan_to_dir(
        layout_path, out / "plan2", plan_config, out / "solution1" / "solution.json", report=report
    )
    tick()
    passes = list(day1)
    if plan2.lines:
        passes += simulate_to_dir(
            scenario_path, out / "day2", config, seed, out / "plan2" / "plan.csv", "pass2", 2
        )
    tick()
    sol2 = solve_dirs(passes, out / "solution2", layout_path, settings, report, area=area)
    tick()
    truth = read_layout(out / "day1" / "truth.csv")
    rows1, rows2 = _compare(sol1, truth, settings), _compare(sol2, truth, settings)
    summary = {
        "scenario": str(scenario_path),
        "plan_config": str(plan_config),
        "seed": seed,
        "first_pass": {
            "plan": sum1,
            "solution_sensors_missing_target": [r["sensor_id"] for r in rows1 if not r["meets"]],
        },
        "follow_up": {
            "plan": sum2,
            "coil_on_ratio": plan2.coil_on_length_m / plan1.coil_on_length_m,
        },
        "final": {
            "sensors": len(rows2),
            "meet_target": sum(r["meets"] for r in rows2),
            "within_3_sigma": sum(r["within_3_sigma"] for r in rows2),
            "mean_nees": float(np.nanmean([r["nees"] for r in rows2])),
            "status": {
                s: sum(r["status"] == s for r in rows2) for s in {r["status"] for r in rows2}
            },
            "solver": sol2.return_status,
        },
    }
    tick()
    write_text(out / "loop.json", json.dumps(json_safe({**summary, "sensors": rows2}), indent=1))
    return LoopResult(summary, rows2)


def _compare(solution, truth, settings):
    """Per sensor: error against the truth, reported sigma, target met, error within 3 sigma."""
    index = truth.index()
    rows = []
    for s in solution.sensors:
        true = truth.pose[index[s.sensor_id]]
        dp = s.pose[:3] - true[:3]
        da = angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(true[3:]))
        err = np.concatenate([dp, np.radians(da)])
        sp, sa = s.sigma_position_m, float(np.degrees(s.sigma[3:]).max())
        ep, ea = float(np.linalg.norm(dp)), float(np.abs(da).max())
        rows.append(
            {
                "sensor_id": s.sensor_id,
                "status": s.status,
                "error_position_m": ep,
                "error_attitude_deg": ea,
                "sigma_position_m": sp,
                "sigma_attitude_deg": sa,
                "meets": bool(
                    sp <= settings.target_position_m and sa <= settings.target_attitude_deg
                ),
                # the target's measures: 3-D position error against 3 x the 3-D sigma, the
                # largest attitude error against 3 x the largest attitude sigma
                "within_3_sigma": bool(ep <= 3 * sp and ea <= 3 * sa),
                "nees": _nees(err, s.cov),
            }
        )
    return rows


def _nees(err, cov):
    try:
        return float(err @ np.linalg.solve(cov, err))
    except np.linalg.LinAlgError:
        return float("nan")


def format_loop(result):
    """The loop's outcome as text: the two plans, and every sensor against the truth."""
    s = result.summary
    p1, p2 = s["first_pass"]["plan"], s["follow_up"]["plan"]
    lines = [
        f"first pass : {p1['lines']} lines, {p1['coil_on_length_m']:.0f} m coil-on, "
        f"{p1['sailing_time_s'] / 60:.1f} min; after solving, "
        f"{len(s['first_pass']['solution_sensors_missing_target'])} sensor(s) short of the "
        f"target: {' '.join(s['first_pass']['solution_sensors_missing_target']) or '-'}",
        f"follow-up  : {p2['lines']} lines, {p2['coil_on_length_m']:.0f} m coil-on "
        f"({100 * s['follow_up']['coil_on_ratio']:.0f} % of the first pass), "
        f"{p2['sailing_time_s'] / 60:.1f} min",
        f"both passes: {s['final']['meet_target']}/{s['final']['sensors']} sensors meet "
        f"{p1['target']['position_m']} m / {p1['target']['attitude_deg']} deg (1-sigma), "
        f"{s['final']['within_3_sigma']}/{s['final']['sensors']} true errors within 3 sigma "
        f"(mean NEES {s['final']['mean_nees']:.1f}, 6 expected)",
        "",
        "error against the truth and reported 1-sigma (3-D position; largest attitude angle):",
        f"{'sensor':<8} {'err_m':>7} {'sigma_m':>8} {'err_deg':>8} {'sigma_deg':>9}  status",
    ]
    for r in result.table:
        lines.append(
            f"{r['sensor_id']:<8} {r['error_position_m']:7.3f} {r['sigma_position_m']:8.3f} "
            f"{r['error_attitude_deg']:8.3f} {r['sigma_attitude_deg']:9.3f}  {r['status']}"
            + ("" if r["within_3_sigma"] else "  (error beyond 3 sigma)")
        )
    return "\n".join(lines)
