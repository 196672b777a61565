"""The commands that run whole jobs: the report, Table 4, the closed loop, the demo and the
built-in examples."""

from pathlib import Path

import click
import numpy as np

from .common import EXIT_CODES, OUT, _emit, _guard, _output_options, _progress, _say, exit_code
from .main import main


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
@click.argument("scenario", type=click.Path(dir_okay=False), required=False, default=None)
@click.option(
    "--runs",
    default=50,
    show_default=True,
    type=click.IntRange(1),
    help="Monte Carlo runs per configuration (each a new simulated survey).",
)
@click.option(
    "--seed",
    default=0,
    show_default=True,
    type=int,
    help="Seed of the runs: run k of every configuration simulates with seed x 100000 + k; "
    "both methods solve the same data.",
)
@click.option(
    "--workers",
    default=2,
    show_default=True,
    type=click.IntRange(1),
    help="Processes of the embedded Dask cluster that runs the Monte Carlo runs (one per core).",
)
@click.option(
    "--scheduler",
    default=None,
    help="A running Dask scheduler (tcp://HOST:8786) instead, or 'sync' (this process).",
)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default=None,
    help="Also write table4.csv, table4.json and table4.png here.",
)
@_output_options
@_guard
def reproduce(*, scenario, runs, seed, workers, scheduler, out):
    """Reproduce the paper's Table 4: every configuration x RUNS Monte Carlo runs, on SCENARIO
    (default: the built-in paper.toml)."""
    from ..examples import scenario_path
    from ..reproduce import format_table, reproduce, write_table

    scenario = scenario or str(scenario_path("paper.toml"))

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
@OUT
@click.option("--config", default=None, help="Equipment configuration (default: the scenario's).")
@click.option("--seed", default=0, show_default=True, type=int, help="Seed of the array.")
@click.option("--report", is_flag=True, help="report.html for both plans and the solution.")
@_output_options
@_guard
def loop(*, scenario, plan_config, out, config, seed, report):
    """The closed loop on a simulated array: plan, sail, solve, plan the follow-up, sail, solve
    both; then the result against the truth."""
    from ..loop import closed_loop

    return _run_loop(
        lambda progress: closed_loop(
            scenario, plan_config, out, config=config, seed=seed, progress=progress, report=report
        ),
        scenario_name=Path(scenario).name,
        out=out,
        seed=seed,
        report=report,
    )


@main.command(
    epilog="Example:\n\n  arraycal demo --out arraycal-demo\n\n"
    "  then open arraycal-demo/solution2/report.html\n\n" + EXIT_CODES
)
@click.option(
    "--out",
    type=click.Path(file_okay=False),
    default="arraycal-demo",
    show_default=True,
    help="Where the example files, plans, simulated passes and solutions go.",
)
@click.option("--seed", default=3, show_default=True, type=int, help="Seed of the array.")
@_output_options
@_guard
def demo(*, out, seed):
    """The closed loop on the built-in 24-sensor array: write the example of `arraycal example
    array24` into --out (array24.toml, its harbour array24-site.toml, layout.csv), then plan the
    first pass, sail it, solve, plan the follow-up over the sensors it left short, sail that,
    solve both; print the result beside the truth and write the reports (plans and final
    solution). The same steps as the README's step-by-step."""
    from ..examples import demo as run_demo

    return _run_loop(
        lambda progress: run_demo(out, seed, progress),
        scenario_name="array24.toml",
        out=out,
        seed=seed,
        report=True,
    )


@main.command(
    epilog="Examples:\n\n  arraycal example array24 --out .\n\n"
    "  arraycal example paper --out mine\n\n" + EXIT_CODES
)
@click.argument("name", type=click.Choice(["array24", "paper", "realism24"]))
@OUT
@click.option(
    "--seed", default=3, show_default=True, type=int, help="Seed of the nominal layout (array24)."
)
@_output_options
@_guard
def example(*, name, out, seed):
    """Write a built-in example into --out: array24 writes its scenario (array24.toml and its
    base paper.toml), the harbour's plan file (array24-site.toml) and the nominal layout
    (layout.csv, the one `simulate --seed SEED --noise-seed N` writes); paper writes the
    paper's scenario (paper.toml); realism24 the 24 sensors surveyed on two days
    (realism24.toml and its bases array24.toml and paper.toml), where the scenario keys of the
    real sea are tried. Existing files are not overwritten."""
    from ..examples import write_example

    written = write_example(name, out, seed)
    _say(f"wrote {', '.join(str(p) for p in written)}")
    _emit({"files": [str(p) for p in written], "seed": seed})


def _run_loop(run, *, scenario_name, out, seed, report):
    from ..io.loopfile import loop_doc
    from ..loop import format_loop

    progress = _progress("closed loop")
    result = run(progress)
    _say(f"arraycal closed loop: {scenario_name}, seed {seed}; everything in {out}")
    _say(format_loop(result))
    if report:
        _say(
            f"\nreports: {Path(out) / 'solution2' / 'report.html'} (the result), "
            f"{Path(out) / 'plan1' / 'report.html'} and {Path(out) / 'plan2' / 'report.html'}"
        )
    _emit({"out": str(out), **loop_doc(result)})
    return exit_code(r.status for r in result.final)
