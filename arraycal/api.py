"""The jobs the command line runs, as library functions: read, compute, write. Nothing prints."""

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np

from .errors import InputError
from .estimate import SensorResult, SolveSettings, solve
from .io.atomic import prepare_output_dir, write_text
from .io.passdir import Layout, read_layout, read_pass, write_layout, write_pass
from .io.solution import file_digest, json_safe, write_solution
from .prepare import prepare
from .scenario import load_scenario
from .simulate import simulate


def simulate_to_dir(scenario_path, out, config=None, seed=0):
    """Simulate a scenario and write its passes, the nominal layout and the truth into ``out``.

    Writes ``out/<pass>/`` (contract pass directories), ``out/layout.csv`` (what the crew
    believes), ``out/truth.csv`` (true poses, layout format) and ``out/truth.json`` (every drawn
    error). Returns the list of pass directories.
    """
    scenario = load_scenario(scenario_path)
    cfg = scenario.config(config)
    out = prepare_output_dir(out, [scenario_path])
    passes, truth, layout = simulate(scenario, cfg, seed)
    dirs = []
    for p in passes:
        write_pass(p, out / p.name)
        dirs.append(out / p.name)
    note = [f"arraycal simulate {Path(scenario_path).name} --config {cfg.name} --seed {seed}"]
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
        "moment_scale": truth.moment_scale,
        "nav_bias_deg": {k: np.degrees(v) for k, v in truth.nav_bias_rad.items()},
        "sensors": {
            sid: {
                "pose_m_deg": np.concatenate([p[:3], np.degrees(p[3:])]),
                "scale_rel": e["scale"],
                "nonorth_deg": np.degrees(e["nonorth"]),
                "linearity_rel": e["linearity"],
            }
            for sid, p, e in zip(truth.ids, truth.pose, truth.sensor_errors.values())
        },
    }
    write_text(out / "truth.json", json.dumps(json_safe(doc), indent=1) + "\n")
    return dirs


def solve_dirs(pass_dirs, out, layout_path=None, settings=None):
    """Read pass directories (and a layout), solve every sensor jointly, write the solution.

    With a layout the solver starts from it (unless ``settings.start`` says otherwise) and reports
    layout sensors without data as unobservable. Returns the ``Solution``.
    """
    settings = settings or SolveSettings()
    if not pass_dirs:
        raise InputError("no pass directory given")
    out = prepare_output_dir(out, list(pass_dirs) + ([layout_path] if layout_path else []))
    passes = [read_pass(d) for d in pass_dirs]
    names = [p.name for p in passes]
    if len(set(names)) != len(names):
        passes = [dataclasses.replace(p, name=str(p.path)) for p in passes]
    layout = read_layout(layout_path) if layout_path else None
    if layout is not None:
        known = set(layout.ids)
        for p in passes:
            for sid in p.sensors:
                if sid not in known:
                    raise InputError(
                        f"sensor '{sid}' is in the data but not in the layout {layout_path}",
                        p.path / "sensors.csv",
                    )
        if settings.start == "search":
            settings = dataclasses.replace(settings, start="layout")
    solution = solve_passes(passes, settings, layout)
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
    from .plots import save_figure, survey_map

    save_figure(survey_map(passes, solution, layout), out / "survey_map.png")
    write_solution(solution, out, inputs)
    return solution


def solve_passes(passes, settings=None, layout=None, rounds=3):
    """Prepare and solve passes; re-interpolate where a clock offset was found, and solve again.

    The NLP applies a pass's clock offset tau to first order (navigation rates times tau), which
    is exact only for small offsets; where |tau| > 10 ms, navigation and monitor are interpolated
    anew at the corrected times and the pass is solved again. The offset reported in
    ``Solution.shared`` is the total.
    """
    offsets = {p.name: 0.0 for p in passes}
    for _ in range(rounds):
        sol = solve(prepare(passes, time_offsets=offsets), settings, layout)
        taus = {n: sol.shared.get(f"pass {n}", {}).get("time_offset_s", {}) for n in offsets}
        if not sol.converged or all(
            not t.get("estimated") or abs(t["value"]) < 0.01 for t in taus.values()
        ):
            break
        offsets = {
            n: offsets[n] + (taus[n]["value"] if taus[n].get("estimated") else 0.0) for n in offsets
        }
    for n, t in taus.items():
        if t.get("estimated"):
            t["value"] += offsets[n]
            t["applied_by_reinterpolation_s"] = offsets[n]
    return _with_dead_sensors(sol, passes)


def _with_dead_sensors(sol, passes):
    """Sensors left out as dead channels in every pass become ``failed`` rows that say why."""
    found = {s.sensor_id for s in sol.sensors if s.samples > 0}
    dead = {}
    for p in passes:
        for sid, why in p.dead.items():
            if sid not in found:
                dead.setdefault(sid, why)
    if dead:
        warnings.warn(f"dead sensor(s) left out: {'; '.join(dead.values())}", stacklevel=3)
    keep = [s for s in sol.sensors if s.sensor_id not in dead]
    nan6 = np.full((6, 6), np.nan)
    for sid, why in dead.items():
        keep.append(SensorResult(sid, np.full(6, np.nan), nan6, np.nan, 0, "failed", why))
    sol.sensors = keep
    return sol
