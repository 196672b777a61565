"""The jobs the command line runs, as library functions: read, compute, write. Nothing prints."""

import concurrent.futures
import contextlib
import dataclasses
import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np

from . import __version__
from .arrays import line_pass
from .data import Layout
from .errors import InputError
from .frames import pose_m_deg
from .geodesy import Site
from .io.aside import Job, aside
from .io.atomic import prepare_output_dir, removed_on_failure, write_text
from .io.fitfile import write_fit_series
from .io.passdir import (
    SIMULATED,
    clear_for_simulate,
    read_layout,
    read_passes,
    write_layout,
    write_pass,
)
from .io.planfile import read_plan, read_plan_config, read_solution_poses, write_plan
from .io.solution import file_digest, json_safe, write_solution
from .plan import followup_plan, initial_plan
from .report import write_report
from .rounds import solve_passes
from .scenario import load_scenario, pass_plan
from .settings import SolveSettings
from .simulate import simulate


@removed_on_failure()
def simulate_to_dir(
    scenario_path, out, *, config=None, seed=0, plan_path=None, pass_name=None, noise_seed=None
):
    """Simulate a scenario and write its passes, the nominal layout and the truth into ``out``.

    Writes ``out/<pass>/`` (contract pass directories), ``out/layout.csv`` (what the crew
    believes), ``out/truth.csv`` (true poses, layout format) and ``out/truth.json`` (every drawn
    error). With ``plan_path`` (a plan.csv) the scenario's passes are replaced by one pass
    ``pass_name`` sailing the plan's lines with the scenario's motion disturbances. With
    ``noise_seed`` the array (truth, layout) comes from ``seed`` alone and the pass noise from
    both (see ``simulate``). Returns the list of pass directories.
    """
    scenario = load_scenario(scenario_path)
    cfg = scenario.config(config)
    inputs = [scenario_path] + ([plan_path] if plan_path else [])
    if plan_path is not None:
        lines, speeds, background = read_plan(plan_path)
        table = line_pass(pass_name or "pass1", [ln.xy for ln in lines], speeds, off_s=background)
        scenario = dataclasses.replace(scenario, passes=[pass_plan(table, plan_path)])
    out = prepare_output_dir(out, inputs)
    passes, truth, layout = simulate(scenario, cfg, seed, noise_seed)
    clear_for_simulate(out, [p.name for p in passes])
    note = [
        f"{SIMULATED}{Path(scenario_path).name} --config {cfg.name} --seed {seed}"
        + (f" --noise-seed {noise_seed}" if noise_seed is not None else "")
        + (f" --plan {plan_path}" if plan_path else "")
        + f" (arraycal {__version__})"
    ]
    dirs = []
    for p in passes:
        write_pass(p, out / p.name, note)
        dirs.append(out / p.name)
    write_layout(layout, out / "layout.csv", note + ["nominal layout: truth plus layout errors"])
    write_layout(
        Layout(truth.ids, truth.pose, np.full((len(truth.ids), 2), np.nan)),
        out / "truth.csv",
        note + ["true sensor poses"],
    )
    doc = {
        "scenario": str(scenario_path),
        "config": cfg.name,
        "seed": seed,
        "noise_seed": noise_seed,
        "plan": str(plan_path) if plan_path else None,
        "moment_scale": truth.moment_scale,
        "nav_bias_deg": {k: np.degrees(v) for k, v in truth.nav_bias_rad.items()},
        "sensors": {
            sid: {
                "pose_m_deg": pose_m_deg(p),
                "scale_rel": e["scale"],
                "nonorth_deg": np.degrees(e["nonorth"]),
                "linearity_rel": e["linearity"],
            }
            for sid, p, e in zip(truth.ids, truth.pose, truth.sensor_errors.values())
        },
    }
    moved = {
        p.name: {
            sid: pose_m_deg(pose)
            for sid, pose, old in zip(truth.ids, scenario.sensor_pose_in(p.name), truth.pose)
            if np.any(pose != old)
        }
        for p in passes
    }
    if any(moved.values()):  # a sensor knocked between passes: its pose in each pass it moved
        doc["moved_pose_m_deg"] = {name: m for name, m in moved.items() if m}
    doc.update(truth.sea)  # the real sea's draws (arraycal.realism), where the scenario has them
    write_text(out / "truth.json", json.dumps(json_safe(doc), indent=1) + "\n")
    return dirs


@removed_on_failure()
def solve_dirs(
    pass_dirs,
    out,
    layout_path=None,
    *,
    settings=None,
    report=False,
    monitor=None,
    area=None,
    progress=None,
    figures=True,
):
    """Read pass directories (and a layout), solve every sensor jointly, write the solution.

    With a layout the solver starts near it (unless ``settings.start`` says otherwise: an explicit
    'search' searches the whole survey, the layout then serving as a prior only) and reports
    layout sensors without data as unobservable. Always writes ``fits.csv.gz`` (the samples of
    each sensor's fit, the 30 worst for larger arrays: ``io.fitfile``), from which ``report``
    draws ``fits/<id>.png``; with ``report``, also ``report.html`` and those figures. ``monitor``
    (a path, IAGA-2002 or CSV) replaces every pass's monitor; ``area`` (a ``SurveyArea``) is
    drawn on the survey map; ``progress(done, total)`` hears of each solver round. The numbers
    come first: solution.csv while fits.csv.gz is written and (with ``figures``) survey_map.png
    drawn beside it (``io.aside``: forked children, the map's forked before the solve to import
    matplotlib while it runs), then solution.json, last.
    Returns the ``Solution``.
    """
    settings = settings or SolveSettings()
    if not pass_dirs:
        raise InputError("no pass directory given")
    if settings.start == "layout" and layout_path is None:
        raise InputError("start 'layout' needs a layout: give --array layout.csv")
    out = prepare_output_dir(
        out, list(pass_dirs) + [p for p in (layout_path, monitor) if p], stale=SOLVE_OUTPUTS
    )
    _distinct(pass_dirs)
    passes = read_passes(pass_dirs, monitor)
    names = [p.name for p in passes]
    if len(set(names)) != len(names):
        passes = [dataclasses.replace(p, name=str(p.path)) for p in passes]
    site = next((Site.from_table(p.site, p.path) for p in passes if p.site), None)
    layout = read_layout(layout_path, site) if layout_path else None
    if layout is not None:
        known = set(layout.ids)
        for p in passes:
            for sid in p.sensors:
                if sid not in known:
                    raise InputError(
                        f"sensor '{sid}' is in the data but not in the layout {layout_path}",
                        p.path / "sensors.csv",
                    )
        _track_near(passes, layout, layout_path)

    def draw(sensors):
        from .plots import save_figure, survey_map

        drawn = SimpleNamespace(sensors=sensors)
        save_figure(survey_map(passes, drawn, layout, area=area), out / "survey_map.png")

    with aside(draw, start=_import_plots) if figures else contextlib.nullcontext(Job()) as fig:
        # the inputs' SHA-256 for solution.json beside the solve (1.6 GB of CSV: 2 s), its
        # thread ended before the next child is forked
        with concurrent.futures.ThreadPoolExecutor(1) as hashing:
            inputs = hashing.submit(_inputs, passes, layout_path, monitor)
            solution = solve_passes(passes, settings, layout, progress=progress)
        fig.send([_as_drawn(s) for s in solution.sensors])
        # fits.csv.gz in a child of its own (formatting 100k rows: 0.5 s), beside solution.csv
        with aside(lambda: write_fit_series(solution, out)) as fits:
            write_solution(
                solution, out, inputs.result(), site=site, before_json=lambda: (fits(), fig())
            )
    if report:
        write_report(out)
    return solution


def _track_near(passes, layout, layout_path):
    """InputError where a pass's coil track comes nowhere near the layout's sensors (more than
    ten times the deepest's depth, and 1 km, from every one): positions of two frames (a UTM
    zone, a [site] of another place), which would solve to nothing or to nonsense."""
    from scipy.spatial import cKDTree

    tree = cKDTree(layout.pose[:, :2])
    reach = max(1000.0, 10 * float(np.max(-layout.pose[:, 2])))
    for p in passes:
        nearest = float(tree.query(p.nav.pose[:: max(1, len(p.nav.time_s) // 5000), :2])[0].min())
        if nearest > reach:
            raise InputError(
                f"the coil's track comes no nearer than {nearest / 1000:.1f} km to any sensor "
                f"of the layout {layout_path}: are the two in one frame (the [site], its crs, "
                "a UTM zone)?",
                p.path,
            )


# an earlier solve's outputs, cleared before a solve into the same directory (solution.json,
# which says a run finished, first)
SOLVE_OUTPUTS = ("solution.json", "solution.csv", "fits.csv.gz", "survey_map.png", "report.html")
SOLVE_OUTPUTS += ("fits/*.png",)
PLAN_OUTPUTS = ("plan.json", "plan.csv", "predicted.csv", "plan.geojson", "plan.gpx")
PLAN_OUTPUTS += ("route.csv", "plan_map.png", "report.html")


def _inputs(passes, layout_path, monitor):
    """What solution.json says was read: every pass's files, the layout and the monitor, with
    their SHA-256."""
    inputs = {
        "passes": [
            {
                "path": str(p.path),
                "files": {f.name: file_digest(f) for f in sorted(p.path.iterdir()) if f.is_file()},
            }
            for p in passes
        ]
    }
    if layout_path:
        inputs["layout"] = {"path": str(layout_path), "sha256": file_digest(layout_path)}
    if monitor:
        inputs["monitor"] = {"path": str(monitor), "sha256": file_digest(monitor)}
    return inputs


def _import_plots():
    """matplotlib's import (0.7 s), in the figure's child while the solve runs."""
    from . import plots  # noqa: F401


def _as_drawn(s):
    """What the survey map draws of a sensor's result, and no more (sent to the figure's
    child through a pipe)."""
    return SimpleNamespace(sensor_id=s.sensor_id, pose=s.pose, cov=s.cov[:2, :2], status=s.status)


def _distinct(pass_dirs):
    """InputError if a pass directory is given twice (by path or as a copy: its data counted
    twice would shrink every sigma by 1/sqrt(2)). A copy is looked for by its files' sizes, and
    by their SHA-256 only where the sizes agree (400 sensors' passes: 1.8 s of hashing)."""
    given = []
    for d in map(Path, pass_dirs):
        for e in given:
            same = d.resolve() == e.resolve()
            if same or _copies(d, e):
                how = "the same directory" if same else "a copy of its data"
                raise InputError(f"pass given twice ({how} as {e}): its data would count twice", d)
        given.append(d)


def _copies(a, b):
    """Whether pass directories ``a`` and ``b`` hold the same sensors.csv and nav.csv."""
    files = [(a / f, b / f) for f in ("sensors.csv", "nav.csv")]
    if not all(x.is_file() and y.is_file() for x, y in files):
        return False
    if any(x.stat().st_size != y.stat().st_size for x, y in files):
        return False
    return all(file_digest(x) == file_digest(y) for x, y in files)


@removed_on_failure()
def plan_to_dir(
    layout_path,
    out,
    *,
    config_path=None,
    solution_path=None,
    grade=None,
    progress=None,
    report=False,
    **overrides,
):
    """Plan a survey of the array in ``layout_path`` and write it into ``out``.

    Without ``solution_path`` the initial survey; with it (an earlier solution.json) the
    follow-up lines for the sensors it left short of the target. ``config_path`` is a plan.toml
    (area, keep-outs, equipment, target, overheads, site); ``grade`` and ``overrides`` (field
    names of ``PlanSettings`` or ``Survey``) take precedence. With ``report``, also
    ``report.html``. Returns the ``Plan``.
    """
    inputs = [layout_path] + [p for p in (config_path, solution_path) if p]
    config = read_plan_config(config_path, grade, **overrides)
    layout = read_layout(layout_path, config.site)
    out = prepare_output_dir(out, inputs, stale=PLAN_OUTPUTS)
    if solution_path is None:
        plan = initial_plan(
            layout, config.survey, config.area, settings=config.settings, progress=progress
        )
    else:
        solved = read_solution_poses(solution_path)
        plan = followup_plan(
            layout, solved, config.survey, config.area, settings=config.settings, progress=progress
        )
    from .plots import plan_map, save_figure

    save_figure(plan_map(plan, layout, config.area), out / "plan_map.png")
    write_plan(plan, out, config, {str(p): file_digest(p) for p in inputs})
    if report:
        write_report(out)
    return plan
