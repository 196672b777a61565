"""The command group and the core commands: simulate, solve, plan."""

from pathlib import Path

import click

from .. import __version__
from ..errors import EXIT_OK
from ..frames import pose_m_deg
from ..settings import SolveSettings
from .common import (
    EXIT_CODES,
    LAYOUT,
    OUT,
    _emit,
    _guard,
    _output_options,
    _progress,
    _say,
    exit_code,
)


@click.group(context_settings={"help_option_names": ["-h", "--help"]}, epilog=EXIT_CODES)
@click.version_option(__version__, prog_name="arraycal")
def main():
    """Calibrate the positions and attitudes of seabed magnetometer arrays with a towed coil.

    \b
    Quick start:
      arraycal demo                 the closed loop on a 24-sensor array: plan, sail,
                                    solve, follow-up, sail, solve; result beside the truth
    """


@main.command(
    epilog="Example:\n\n  arraycal simulate scenarios/paper.toml --out sim --config L-L5 "
    "--seed 3\n\n  arraycal simulate scenarios/array24.toml --plan plan1/plan.csv --seed 3 "
    "--noise-seed 1 --out day1\n\n" + EXIT_CODES
)
@click.argument("scenario", type=click.Path(dir_okay=False))
@OUT
@click.option("--config", default=None, help="Equipment configuration, e.g. 'H-H(5)' or H-H5.")
@click.option("--seed", default=0, show_default=True, type=int, help="Random seed.")
@click.option(
    "--plan",
    "plan_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="Sail this plan.csv (from arraycal plan) instead of the scenario's passes.",
)
@click.option("--pass-name", default="pass1", show_default=True, help="Name of the --plan pass.")
@click.option(
    "--noise-seed",
    type=int,
    default=None,
    help="Draw the pass noise from (seed, noise-seed): the same array surveyed again; the "
    "layout.csv written is then the same for every noise seed (the one `arraycal example` and "
    "`arraycal demo` write). Without it, --seed draws everything, layout.csv included.",
)
@_output_options
@_guard
def simulate(*, scenario, out, config, seed, plan_path, pass_name, noise_seed):
    """Simulate SCENARIO: write pass directories, layout.csv, truth.csv and truth.json to --out
    (replacing an earlier simulate's; any other file in their place is refused)."""
    from ..api import simulate_to_dir

    dirs = simulate_to_dir(
        scenario,
        out,
        config=config,
        seed=seed,
        plan_path=plan_path,
        pass_name=pass_name,
        noise_seed=noise_seed,
    )
    dirs = [Path(out) / Path(d).name for d in dirs]  # as --out was given, like the layout
    _say(f"wrote {', '.join(str(d) for d in dirs)} and {Path(out) / 'layout.csv'}")
    _emit({"passes": [str(d) for d in dirs], "layout": str(Path(out) / "layout.csv"), "seed": seed})


@main.command(
    epilog="Example:\n\n  arraycal solve sim/pass1 --out sol --array sim/layout.csv\n\n"
    + EXIT_CODES
)
@click.argument("passes", nargs=-1, required=True, type=click.Path(file_okay=False))
@OUT
@click.option(
    "--array",
    "layout",
    type=click.Path(dir_okay=False),
    default=None,
    help="Nominal layout.csv: starting poses and the list of sensors expected.",
)
@click.option(
    "--method",
    type=click.Choice(["full", "paper"]),
    default="full",
    show_default=True,
    help="full: joint self-calibration, shared errors, weighted and robust; paper: eqs. 9-10.",
)
@click.option("--no-self-calibration", is_flag=True, help="Do not estimate sensor scale/axes.")
@click.option("--no-moment-scale", is_flag=True, help="Do not estimate the coil moment scale.")
@click.option("--no-nav-bias", is_flag=True, help="Do not estimate navigation attitude biases.")
@click.option("--no-time-offset", is_flag=True, help="Do not estimate the clock offset.")
@click.option("--no-robust", is_flag=True, help="Plain least squares instead of Huber.")
@click.option(
    "--assume-fixed",
    is_flag=True,
    help="One pose per sensor for every pass: no test for sensors that moved between passes.",
)
@click.option(
    "--start",
    type=click.Choice(["search", "layout", "paper"]),
    default=None,
    help="Starting poses: grid search + Wahba over the whole survey (no prior needed), the "
    "same search near each --array position, or the paper's fixed start (0, 0, -31 m, 0, 0, "
    "0).  [default: layout with --array, else search]",
)
@click.option("--verbose", is_flag=True, help="Show IPOPT's iterations.")
@click.option("--report", is_flag=True, help="Also write fits/*.png and report.html.")
@click.option(
    "--figures/--no-figures",
    default=True,
    show_default=True,
    help="Draw survey_map.png (after solution.csv is written, before solution.json).",
)
@click.option(
    "--monitor",
    type=click.Path(dir_okay=False),
    default=None,
    help="Monitor file for every pass (IAGA-2002 or CSV), instead of pass.toml's.",
)
@click.option(
    "--config",
    "plan_config",
    type=click.Path(dir_okay=False),
    default=None,
    help="A plan file: its survey area and keep-out zones are drawn on the survey map.",
)
@_output_options
@_guard
def solve(
    *,
    passes,
    out,
    layout,
    method,
    no_self_calibration,
    no_moment_scale,
    no_nav_bias,
    no_time_offset,
    no_robust,
    assume_fixed,
    start,
    verbose,
    report,
    figures,
    monitor,
    plan_config,
):
    """Solve every sensor found in PASSES (one or more pass directories) in one NLP."""
    from ..api import solve_dirs
    from ..io.planfile import read_plan_config

    progress = _progress("solving, round")
    area = read_plan_config(plan_config).area if plan_config else None
    sol = solve_dirs(
        [Path(p) for p in passes],
        out,
        layout,
        settings=SolveSettings(
            method=method,
            start=start,
            verbose=verbose,
            self_calibration=not no_self_calibration,
            moment_scale=not no_moment_scale,
            nav_bias=not no_nav_bias,
            time_offset=not no_time_offset,
            robust=not no_robust,
            assume_fixed=assume_fixed,
        ),
        report=report,
        monitor=monitor,
        area=area,
        progress=progress,
        figures=figures,
    )
    progress.close()
    _say(_solution_table(sol))
    _say(
        f"solver: {sol.return_status}, {sol.iterations} iterations; wrote "
        f"{Path(out) / 'solution.csv'} and solution.json" + (", report.html" if report else "")
    )
    _emit(_solution_summary(sol, out))
    return exit_code(s.status for s in sol.sensors)


def _solution_summary(sol, out):
    counts = {}
    for s in sol.sensors:
        counts[s.status] = counts.get(s.status, 0) + 1
    return {
        "out": str(out),
        "return_status": sol.return_status,
        "converged": sol.converged,
        "iterations": sol.iterations,
        "status": counts,
        "sensors": [
            {
                "sensor_id": s.sensor_id,
                "status": s.status,
                "pose_m_deg": pose_m_deg(s.pose),
                "sigma_m_deg": pose_m_deg(s.sigma),
                "rms_nT": s.rms_nT,
                "note": s.note,
            }
            for s in sol.sensors
        ],
    }


@main.command(
    epilog="Examples:\n\n  arraycal plan --array layout.csv --config site.toml --out plan1\n\n"
    "  arraycal plan --array layout.csv --solution sol1/solution.json --out plan2\n\n" + EXIT_CODES
)
@LAYOUT
@OUT
@click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False),
    default=None,
    help="plan.toml: area, keep-out zones, equipment, target, overheads, site origin.",
)
@click.option(
    "--solution",
    type=click.Path(dir_okay=False),
    default=None,
    help="An earlier solution.json: plan follow-up lines for the sensors it left short.",
)
@click.option("--grade", type=click.Choice(["low", "high"]), default=None, help="Equipment grade.")
@click.option("--target-position-m", type=float, default=None, help="1-sigma 3-D target (0.05).")
@click.option("--target-attitude-deg", type=float, default=None, help="1-sigma target (0.2).")
@click.option("--speed-mps", type=float, default=None, help="Survey speed (2.0).")
@click.option("--budget-s", type=float, default=None, help="Sailing time the plan may take (s).")
@click.option("--report", is_flag=True, help="Also write report.html.")
@_output_options
@_guard
def plan(
    *,
    layout,
    out,
    config_path,
    solution,
    grade,
    target_position_m,
    target_attitude_deg,
    speed_mps,
    budget_s,
    report,
):
    """Plan a survey of the array: the initial lines, or (with --solution) the follow-up.

    Writes plan.csv (lines in sailing order), predicted.csv (predicted 1-sigma per sensor),
    route.csv (with transits), plan_map.png, plan.json, and with a [site] plan.geojson and
    plan.gpx."""
    from ..api import plan_to_dir
    from ..io.planfile import summary_doc

    progress = _progress("planning")
    result = plan_to_dir(
        layout,
        out,
        config_path=config_path,
        solution_path=solution,
        grade=grade,
        progress=progress,
        report=report,
        target_position_m=target_position_m,
        target_attitude_deg=target_attitude_deg,
        speed_mps=speed_mps,
        budget_s=budget_s,
    )
    progress.close()
    summary = result.summary()
    _say(format_plan_summary(summary))
    also = ", plan.geojson, plan.gpx" if (Path(out) / "plan.gpx").is_file() else ""
    also += ", report.html" if report else ""
    _say(f"wrote {Path(out) / 'plan.csv'}, predicted.csv, route.csv, plan_map.png{also}, plan.json")
    _emit({"out": str(out), **summary_doc(summary)})
    return EXIT_OK


def format_plan_summary(summary):
    """A ``PlanSummary`` as text."""
    miss = summary.missing_target
    lines = [
        f"{summary.kind} plan: {summary.lines} lines, "
        f"{summary.coil_on_length_m:.0f} m coil-on, {summary.transit_length_m:.0f} m "
        f"transit, {summary.sailing_time_s / 60:.1f} min sailing",
        f"predicted worst sensor {summary.worst_position_sensor}: "
        f"{summary.worst_position_sigma_m:.3f} m; worst attitude "
        f"{summary.worst_attitude_deg:.3f} deg; {len(miss)} of {summary.sensors} sensors "
        f"miss the target {summary.target.position_m} m / "
        f"{summary.target.attitude_deg} deg",
    ]
    lines += [f"  {sid}: {why}" for sid, why in miss.items()]
    return "\n".join(lines)


def _solution_table(sol):
    head = (
        f"{'sensor':<8} {'':<6} {'x_m':>9} {'y_m':>9} {'z_m':>9} {'head_deg':>9} "
        f"{'pitch_deg':>9} {'roll_deg':>9}  {'rms_nT':>6} {'n':>6}  status"
    )
    lines = [head]
    for s in sol.sensors:
        lines.append(
            f"{s.sensor_id:<8} {'solved':<6} "
            + " ".join(f"{v:9.3f}" for v in pose_m_deg(s.pose))
            + f"  {s.rms_nT:6.3f} {s.samples:6d}  {s.status}"
        )
        lines.append(f"{'':<8} {'1-sig':<6} " + " ".join(f"{v:9.3f}" for v in pose_m_deg(s.sigma)))
        if s.note:
            lines.append(f"{'':<8} note: {s.note}")
    return "\n".join(lines)
