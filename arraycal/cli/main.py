"""Command definitions. Each command parses, calls one library function and reports."""

import functools
import json
import sys
import warnings
from pathlib import Path

import click
import numpy as np

from .. import __version__
from ..errors import EXIT_INTERNAL, EXIT_NOT_CONVERGED, EXIT_OK, EXIT_UNOBSERVABLE, ArraycalError
from ..frames import pose_m_deg
from ..settings import SolveSettings
from .progress import Progress

REPO_SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"

EXIT_CODES = """Exit codes: 0 success; 1 internal error; 2 usage error; 3 bad input (the message
names the file, line or column); 4 some sensor failed (the solver did not converge, or its
channel is dead); 5 some sensor is unobservable from the data (its row says so)."""


def _guard(func):
    """Turn library errors into one line on stderr and the documented exit code; no traceback."""

    @functools.wraps(func)
    def wrapper(*args, **kwargs):
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                code = func(*args, **kwargs)
            except ArraycalError as err:
                click.echo(f"arraycal: error: {err}", err=True)
                sys.exit(err.exit_code)
            except click.ClickException:  # a usage error found by the command: exit 2
                raise
            except KeyboardInterrupt:
                click.echo("arraycal: interrupted", err=True)
                sys.exit(130)
            except Exception as err:  # a bug: say so in one line
                click.echo(
                    f"arraycal: internal error: {type(err).__name__}: {err} (please report it)",
                    err=True,
                )
                sys.exit(EXIT_INTERNAL)
            finally:
                for w in caught:
                    click.echo(f"arraycal: warning: {w.message}", err=True)
        sys.exit(code or EXIT_OK)

    return wrapper


def _output_options(func):
    """--json (a machine-readable summary on stdout, nothing else there) and --quiet (no text,
    no progress; errors still go to stderr) for a command."""

    @functools.wraps(func)
    def wrapper(*args, json_out=False, quiet=False, **kwargs):
        meta = click.get_current_context().meta
        meta["arraycal.json"], meta["arraycal.quiet"] = json_out, quiet or json_out
        return func(*args, **kwargs)

    wrapper = click.option(
        "--json", "json_out", is_flag=True, help="Print a JSON summary on stdout instead of text."
    )(wrapper)
    return click.option("--quiet", is_flag=True, help="No text and no progress on success.")(
        wrapper
    )


def _say(text):
    if not click.get_current_context().meta.get("arraycal.quiet"):
        click.echo(text)


def _emit(doc):
    if click.get_current_context().meta.get("arraycal.json"):
        from ..io.solution import json_safe

        click.echo(json.dumps(json_safe(doc), indent=1))


def _progress(label):
    return Progress(
        label, False if click.get_current_context().meta.get("arraycal.quiet") else None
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
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output directory.")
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
    help="Draw the pass noise from (seed, noise-seed): the same array surveyed again.",
)
@_output_options
@_guard
def simulate(*, scenario, out, config, seed, plan_path, pass_name, noise_seed):
    """Simulate SCENARIO: write pass directories, layout.csv, truth.csv and truth.json to --out."""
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
    _say(f"wrote {', '.join(str(d) for d in dirs)} and {Path(out) / 'layout.csv'}")
    _emit({"passes": [str(d) for d in dirs], "layout": str(Path(out) / "layout.csv"), "seed": seed})


@main.command(
    epilog="Example:\n\n  arraycal solve sim/pass1 --out sol --array sim/layout.csv\n\n"
    + EXIT_CODES
)
@click.argument("passes", nargs=-1, required=True, type=click.Path(file_okay=False))
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output directory.")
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
    "--start",
    type=click.Choice(["search", "layout", "paper"]),
    default="search",
    show_default=True,
    help="Starting poses: grid search + Wahba (no prior needed), the "
    "layout, or the paper's fixed start (0, 0, -31 m, 0, 0, 0).",
)
@click.option("--verbose", is_flag=True, help="Show IPOPT's iterations.")
@click.option("--report", is_flag=True, help="Also write fits/*.png and report.html.")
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
    start,
    verbose,
    report,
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
        ),
        report=report,
        monitor=monitor,
        area=area,
        progress=progress,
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
@click.option(
    "--array", "layout", required=True, type=click.Path(dir_okay=False), help="Nominal layout.csv."
)
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output directory.")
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
    _say(f"wrote {Path(out) / 'plan.csv'}, predicted.csv, route.csv, plan_map.png, plan.json")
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


@main.command(
    epilog="Examples:\n\n  arraycal report sol1\n\n  arraycal report plan1\n\n" + EXIT_CODES
)
@click.argument("directory", type=click.Path(file_okay=False, exists=False))
@_output_options
@_guard
def report(*, directory):
    """Write DIRECTORY/report.html: one self-contained page (figures embedded) for a solve or a
    plan output directory, readable offline."""
    from ..report import write_report

    path = write_report(directory)
    _say(f"wrote {path}")
    _emit({"report": str(path)})


@main.command(
    epilog="Example:\n\n  arraycal reproduce scenarios/paper.toml --runs 50 --out table4"
    "\n\n" + EXIT_CODES
)
@click.argument(
    "scenario", type=click.Path(dir_okay=False), default=str(REPO_SCENARIOS / "paper.toml")
)
@click.option("--runs", default=50, show_default=True, type=click.IntRange(1))
@click.option("--seed", default=0, show_default=True, type=int)
@click.option("--workers", default=2, show_default=True, type=click.IntRange(1))
@click.option("--scheduler", default=None, help="tcp://HOST:8786, or 'sync' (as arraycal study).")
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Also write table4.csv, table4.json and table4.png here.",
)
@_output_options
@_guard
def reproduce(*, scenario, runs, seed, workers, scheduler, out):
    """Reproduce the paper's Table 4: every configuration x RUNS Monte Carlo runs (on Dask)."""
    from ..reproduce import format_table, reproduce, write_table

    progress = _progress("reproduce")
    results = reproduce(
        scenario, runs, seed, workers=workers, scheduler=scheduler, progress=progress
    )
    _say(format_table(results))
    if out:
        write_table(results, out, {"scenario": scenario, "runs": runs, "seed": seed})
        _say(f"wrote {Path(out) / 'table4.csv'}, table4.json and table4.png")
    _emit(
        {
            "seed": seed,
            "runs": runs,
            "results": [
                {
                    "config": r.name,
                    "method": r.method,
                    "mean_e_s_m": float(np.mean(r.e_s)),
                    "mean_e_o_deg": float(np.mean(r.e_o)),
                }
                for r in results
            ],
        }
    )


@main.command(
    epilog="Example:\n\n  arraycal loop scenarios/array24.toml scenarios/array24-site.toml "
    "--out loop --seed 3\n\n" + EXIT_CODES
)
@click.argument("scenario", type=click.Path(dir_okay=False))
@click.argument("plan_config", type=click.Path(dir_okay=False))
@click.option("--out", required=True, type=click.Path(file_okay=False), help="Output directory.")
@click.option("--config", default=None, help="Equipment configuration (default: the scenario's).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the array.")
@click.option("--report", is_flag=True, help="report.html for both plans and the solution.")
@_output_options
@_guard
def loop(*, scenario, plan_config, out, config, seed, report):
    """The closed loop on a simulated array: plan, sail, solve, plan the follow-up, sail, solve
    both; then the result against the truth."""
    return _run_loop(
        scenario=scenario, plan_config=plan_config, out=out, config=config, seed=seed, report=report
    )


@main.command(epilog=EXIT_CODES)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default="arraycal-demo",
    show_default=True,
    help="Where the plans, simulated passes and solutions go.",
)
@click.option("--seed", default=3, show_default=True, type=int)
@_output_options
@_guard
def demo(*, out, seed):
    """The closed loop on the built-in 24-sensor array (scenarios/array24.toml with the harbour
    of scenarios/array24-site.toml): plan the first pass, sail it, solve, plan the follow-up
    over the sensors it left short, sail that, solve both; print the result beside the truth
    and write the reports (plans and final solution)."""
    return _run_loop(
        scenario=REPO_SCENARIOS / "array24.toml",
        plan_config=REPO_SCENARIOS / "array24-site.toml",
        out=out,
        config=None,
        seed=seed,
        report=True,
    )


def _run_loop(*, scenario, plan_config, out, config, seed, report):
    from ..io.loopfile import loop_doc
    from ..loop import closed_loop, format_loop

    progress = _progress("closed loop")
    result = closed_loop(
        scenario, plan_config, out, config=config, seed=seed, progress=progress, report=report
    )
    _say(f"arraycal closed loop: {Path(scenario).name}, seed {seed}; everything in {out}")
    _say(format_loop(result))
    if report:
        _say(
            f"\nreports: {Path(out) / 'solution2' / 'report.html'} (the result), "
            f"{Path(out) / 'plan1' / 'report.html'} and {Path(out) / 'plan2' / 'report.html'}"
        )
    _emit({"out": str(out), **loop_doc(result)})
    return exit_code(r.status for r in result.final)


def exit_code(statuses):
    """The exit code of a run whose sensors ended with ``statuses``: 4 if any failed, else 5 if
    any is unobservable, else 0."""
    status = set(statuses)
    if "failed" in status:
        return EXIT_NOT_CONVERGED
    if "unobservable" in status:
        return EXIT_UNOBSERVABLE
    return EXIT_OK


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
