"""``arraycal study``: will this plan work? (a Monte Carlo study on Dask, ``arraycal.study``)."""

from pathlib import Path

import click

from ..errors import EXIT_OK
from .common import EXIT_CODES, OUT, _emit, _guard, _output_options, _progress, _say
from .main import main


@main.command(
    epilog="Examples:\n\n  arraycal study plan1 --scenario scenarios/array24.toml --runs 200 "
    "--out study1\n\n  arraycal study plan1 --scenario scenarios/array24.toml --runs 200 "
    "--out study1 --scheduler tcp://10.0.0.5:8786\n\n" + EXIT_CODES
)
@click.argument("plan_dir", type=click.Path(file_okay=False))
@click.option(
    "--scenario",
    required=True,
    type=click.Path(dir_okay=False),
    help="Scenario TOML: the equipment, motion and error sources the plan is sailed with.",
)
@click.option("--runs", required=True, type=click.IntRange(1), help="Monte Carlo runs.")
@OUT
@click.option("--seed", default=0, show_default=True, type=click.IntRange(0), help="Random seed.")
@click.option("--config", default=None, help="Equipment configuration (default: the scenario's).")
@click.option(
    "--array",
    "layout",
    type=click.Path(dir_okay=False),
    default=None,
    help="The nominal layout.csv (default: the one the plan was made from, per plan.json).",
)
@click.option(
    "--fixed-array",
    is_flag=True,
    help="Hold the true array at the scenario's sensors instead of drawing it around the layout.",
)
@click.option(
    "--workers",
    type=click.IntRange(1),
    default=None,
    help="Worker processes of the embedded Dask cluster (default: one per core).",
)
@click.option(
    "--scheduler",
    default=None,
    help="A running Dask scheduler (tcp://HOST:8786) instead of the embedded cluster; "
    "'sync' runs every run in this process, one after another.",
)
@_output_options
@_guard
def study(*, plan_dir, scenario, runs, out, seed, config, layout, fixed_array, workers, scheduler):
    """Will this plan work? Sail the plan in PLAN_DIR (an `arraycal plan` output) RUNS times
    with every error source of SCENARIO drawn anew and the true array drawn within the layout's
    sigmas, solve each run as a crew would, and count the runs in which every sensor meets the
    plan's target. Writes study.csv (per sensor), study.png and study.json (last)."""
    from ..study import study_to_dir

    if workers is not None and scheduler is not None:
        raise click.UsageError("--workers sizes the embedded cluster; not with --scheduler")
    progress = _progress("study")
    result = study_to_dir(
        plan_dir,
        scenario,
        out,
        runs=runs,
        seed=seed,
        config=config,
        fixed_array=fixed_array,
        layout_path=layout,
        workers=workers,
        scheduler=scheduler,
        progress=progress,
    )
    _say(format_study(result))
    _say(f"wrote {Path(out) / 'study.csv'}, study.png and study.json")
    _emit(
        {
            "out": str(out),
            "runs": result.runs,
            "p_all_meet": result.p_all_meet,
            "p_all_meet_interval": result.p_all_meet_interval,
            "p_predicted_meet": result.p_predicted_meet,
            "predicted_meeting": result.predicted_meeting,
            "sensors": len(result.sensors),
            "missed_runs": len(result.missed_runs),
        }
    )
    return EXIT_OK


def format_study(result, most=10):
    """A ``StudyResult`` as text: p_all_meet beside the prediction, and the likeliest misses."""
    lo, hi = result.p_all_meet_interval
    t = result.target
    lines = [
        f"{result.runs} runs: every sensor met {t.position_m} m / {t.attitude_deg} deg in "
        f"{100 * result.p_all_meet:.1f} % of them (95 % interval {100 * lo:.1f}-{100 * hi:.1f} "
        f"%); the plan predicts {result.predicted_meeting} of {len(result.sensors)} sensors to "
        "meet it"
    ]
    if result.p_predicted_meet is not None and result.predicted_meeting < len(result.sensors):
        plo, phi = result.p_predicted_meet_interval
        lines.append(
            f"the {result.predicted_meeting} predicted to meet it all did in "
            f"{100 * result.p_predicted_meet:.1f} % (95 % interval {100 * plo:.1f}-"
            f"{100 * phi:.1f} %)"
        )
    if result.missed_runs:
        lines.append(
            f"{len(result.missed_runs)} run(s) gave no solution, e.g. run "
            f"{result.missed_runs[0][0]}: {result.missed_runs[0][1]}"
        )
    for message, runs in result.warnings[:3]:
        lines.append(f"warning in {runs} run(s): {message}")
    lines += [
        "",
        "sensors most likely to miss (spread: Monte Carlo RMS error / predicted sigma):",
        f"{'sensor':<8} {'p_meet':>6} {'predicted':>9} {'pred_m':>7} {'spread_m':>8} "
        f"{'ratio':>5} {'pred_deg':>8} {'spread_deg':>10} {'ratio':>5} {'NEES':>5}",
    ]
    for s in result.most_likely_to_miss(most):
        lines.append(
            f"{s.sensor_id:<8} {s.p_meet:6.2f} {'meets' if s.predicted_meets else 'misses':>9} "
            f"{s.predicted_sigma_position_m:7.3f} {s.spread_position_m:8.3f} "
            f"{s.ratio_position:5.2f} {s.predicted_sigma_attitude_deg:8.3f} "
            f"{s.spread_attitude_deg:10.3f} {s.ratio_attitude:5.2f} {s.mean_nees:5.1f}"
        )
    return "\n".join(lines)
