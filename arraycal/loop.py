"""The closed loop, as a crew would run it with the command line, on a simulated array:

plan the first pass from the nominal layout -> sail it (simulate) -> solve -> plan the
follow-up from that solution -> sail it -> solve both passes together; then compare with the
truth. Every step reads and writes the contract's files, exactly as ``arraycal plan``,
``arraycal simulate --plan`` and ``arraycal solve`` do.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .api import plan_to_dir, simulate_to_dir, solve_dirs
from .frames import angle_diff_deg
from .io.atomic import prepare_output_dir, removed_on_failure
from .io.loopfile import write_loop
from .io.passdir import read_layout, write_layout
from .io.planfile import read_plan_config
from .scenario import load_scenario
from .settings import SolveSettings
from .simulate import nominal_layout


@dataclass(frozen=True)
class SensorCheck:
    """One solved sensor against the truth: errors (3-D position, largest attitude angle), its
    reported 1-sigma (same measures), whether it meets the target and whether the true error
    lies within 3 sigma, and its NEES (chi-square(6) if the covariance is honest)."""

    sensor_id: str
    status: str
    error_position_m: float
    error_attitude_deg: float
    sigma_position_m: float
    sigma_attitude_deg: float
    meets: bool
    within_3_sigma: bool
    nees: float


@dataclass
class LoopResult:
    """The closed loop's plans, what the first pass left short, and the final check."""

    scenario: str
    plan_config: str
    seed: int
    first_plan: object  # PlanSummary
    first_short: list  # sensor ids short of the target after solving the first pass
    followup_plan: object  # PlanSummary
    coil_on_ratio: float  # follow-up coil-on length over the first pass's
    final: list  # SensorCheck per sensor, after both passes
    solver: str

    @property
    def meet_target(self):
        return sum(r.meets for r in self.final)

    @property
    def within_3_sigma(self):
        return sum(r.within_3_sigma for r in self.final)

    @property
    def mean_nees(self):
        return float(np.nanmean([r.nees for r in self.final]))

    @property
    def status_counts(self):
        return {s: sum(r.status == s for r in self.final) for s in {r.status for r in self.final}}


@removed_on_failure()
def closed_loop(
    scenario_path, plan_config, out, *, config=None, seed=0, progress=None, report=False
):
    """Run the loop into ``out`` (see the module docstring); returns a ``LoopResult`` and writes
    ``out/loop.json``. ``progress(step, total)`` is told as each of the seven steps ends. With
    ``report``, the two plans and the final solution get their report.html. Sensors are judged
    against the plan file's target."""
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
    plan1 = plan_to_dir(layout_path, out / "plan1", config_path=plan_config, report=report)
    tick()

    def sail(day):  # the simulated boat sails plan<day> on day<day>, the same array
        return simulate_to_dir(
            scenario_path,
            out / f"day{day}",
            config=config,
            seed=seed,
            plan_path=out / f"plan{day}" / "plan.csv",
            pass_name=f"pass{day}",
            noise_seed=day,
        )

    day1 = sail(1)
    tick()
    plan_file = read_plan_config(plan_config)
    target = plan_file.settings.target
    settings = SolveSettings(
        target_position_m=target.position_m, target_attitude_deg=target.attitude_deg
    )
    sol1 = solve_dirs(day1, out / "solution1", layout_path, settings=settings, area=plan_file.area)
    tick()
    plan2 = plan_to_dir(
        layout_path,
        out / "plan2",
        config_path=plan_config,
        solution_path=out / "solution1" / "solution.json",
        report=report,
    )
    tick()
    passes = list(day1)
    if plan2.lines:
        passes += sail(2)
    tick()
    sol2 = solve_dirs(
        passes,
        out / "solution2",
        layout_path,
        settings=settings,
        report=report,
        area=plan_file.area,
    )
    tick()
    truth = read_layout(out / "day1" / "truth.csv")
    result = LoopResult(
        scenario=str(scenario_path),
        plan_config=str(plan_config),
        seed=seed,
        first_plan=plan1.summary(),
        first_short=[r.sensor_id for r in check(sol1, truth, target) if not r.meets],
        followup_plan=plan2.summary(),
        coil_on_ratio=plan2.coil_on_length_m / plan1.coil_on_length_m,
        final=check(sol2, truth, target),
        solver=sol2.return_status,
    )
    tick()
    write_loop(result, out / "loop.json")
    return result


def check(solution, truth, target):
    """``SensorCheck`` of every solved sensor against the ``truth`` (a ``Layout``) and the
    ``Target``."""
    index = truth.index()
    rows = []
    for s in solution.sensors:
        true = truth.pose[index[s.sensor_id]]
        dp = s.pose[:3] - true[:3]
        da = angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(true[3:]))
        err = np.concatenate([dp, np.radians(da)])
        sp, sa = s.sigma_position_m, s.sigma_attitude_deg
        ep, ea = float(np.linalg.norm(dp)), float(np.abs(da).max())
        rows.append(
            SensorCheck(
                sensor_id=s.sensor_id,
                status=s.status,
                error_position_m=ep,
                error_attitude_deg=ea,
                sigma_position_m=sp,
                sigma_attitude_deg=sa,
                meets=bool(target.meets(sp, sa)),
                # the target's measures: 3-D position error against 3 x the 3-D sigma, the
                # largest attitude error against 3 x the largest attitude sigma
                within_3_sigma=bool(ep <= 3 * sp and ea <= 3 * sa),
                nees=_nees(err, s.cov),
            )
        )
    return rows


def _nees(err, cov):
    try:
        return float(err @ np.linalg.solve(cov, err))
    except np.linalg.LinAlgError:
        return float("nan")


def format_loop(result):
    """The loop's outcome as text: the two plans, and every sensor against the truth."""
    p1, p2 = result.first_plan, result.followup_plan
    n = len(result.final)
    lines = [
        f"first pass : {p1.lines} lines, {p1.coil_on_length_m:.0f} m coil-on, "
        f"{p1.sailing_time_s / 60:.1f} min; after solving, "
        f"{len(result.first_short)} sensor(s) short of the "
        f"target: {' '.join(result.first_short) or '-'}",
        f"follow-up  : {p2.lines} lines, {p2.coil_on_length_m:.0f} m coil-on "
        f"({100 * result.coil_on_ratio:.0f} % of the first pass), "
        f"{p2.sailing_time_s / 60:.1f} min",
        f"both passes: {result.meet_target}/{n} sensors meet "
        f"{p1.target.position_m} m / {p1.target.attitude_deg} deg (1-sigma), "
        f"{result.within_3_sigma}/{n} true errors within 3 sigma "
        f"(mean NEES {result.mean_nees:.1f}, 6 expected)",
        "",
        "error against the truth and reported 1-sigma (3-D position; largest attitude angle):",
        f"{'sensor':<8} {'err_m':>7} {'sigma_m':>8} {'err_deg':>8} {'sigma_deg':>9}  status",
    ]
    for r in result.final:
        lines.append(
            f"{r.sensor_id:<8} {r.error_position_m:7.3f} {r.sigma_position_m:8.3f} "
            f"{r.error_attitude_deg:8.3f} {r.sigma_attitude_deg:9.3f}  {r.status}"
            + ("" if r.within_3_sigma else "  (error beyond 3 sigma)")
        )
    return "\n".join(lines)
