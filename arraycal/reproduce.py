"""Monte Carlo reproduction of the paper's Table 4: every configuration, N runs, e_s and e_o.

e_s = |p_opt - p_true| (m, eq. 11) and e_o = max(|d psi|, |d theta|, |d phi|) (deg, eq. 12),
averaged over the runs of each configuration (the paper's 50).
"""

import json
import warnings
from dataclasses import dataclass

import numpy as np

from .api import solve_passes
from .engine import Engine
from .frames import angle_diff_deg
from .io.atomic import removed_on_failure
from .scenario import load_scenario
from .settings import SolveSettings
from .simulate import simulate


@dataclass
class ConfigResult:
    name: str
    method: str
    paper: tuple | None
    target: tuple | None
    e_s: np.ndarray  # (runs,) m
    e_o: np.ndarray  # (runs,) deg
    sigma_position: np.ndarray  # (runs,) reported 3-D position sigma, m
    nees: np.ndarray  # (runs,) normalised estimation error squared of the 6-D pose
    failures: int


def pose_errors(sensor, true_pose):
    """(e_s m, e_o deg, NEES) of one sensor's estimate against its true pose (6,) m/rad."""
    dp = sensor.pose[:3] - true_pose[:3]
    da = np.radians(angle_diff_deg(np.degrees(sensor.pose[3:]), np.degrees(true_pose[3:])))
    e = np.concatenate([dp, da])
    try:
        nees = float(e @ np.linalg.solve(sensor.cov, e))
    except np.linalg.LinAlgError:
        nees = np.nan
    return float(np.linalg.norm(dp)), float(np.degrees(np.abs(da)).max()), nees


def run_one(scenario, config, seed, methods):
    """One Monte Carlo run: simulate once, solve with each settings of ``methods`` (a dict).

    Returns {method: (e_s m, e_o deg, sigma3d m, NEES, ok)} for the scenario's first sensor.
    """
    passes, truth, _ = simulate(scenario, config, seed)
    out = {}
    for name, settings in methods.items():
        s = solve_passes(passes, settings).by_id()[truth.ids[0]]
        e_s, e_o, nees = pose_errors(s, truth.pose[0])
        out[name] = (e_s, e_o, s.sigma_position_m, nees, s.status != "failed")
    return out


def reproduce_task(args):
    """One run of ``reproduce`` on a worker: (scenario path, configuration, seed, methods)."""
    path, config, seed, methods = args
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return run_one(load_scenario(path), config, seed, methods)


def default_methods(scenario):
    """The paper's estimator from the paper's start, and the full method from no prior."""
    start = scenario.solver.get("paper_start")
    paper = (
        SolveSettings(method="paper", start="paper", paper_start=tuple(start))
        if start
        else SolveSettings(method="paper")
    )
    return {"paper": paper, "full": SolveSettings(method="full")}


def reproduce(
    scenario_path,
    runs=50,
    seed=0,
    *,
    workers=2,
    scheduler=None,
    methods=None,
    progress=None,
    configs=None,
):
    """Run every configuration of the scenario ``runs`` times with each method (same data).

    Run k of every configuration uses seed ``seed * 100_000 + k``. The runs go to an
    ``arraycal.engine.Engine(workers=..., scheduler=...)`` (an embedded Dask cluster of
    ``workers`` processes, a running cluster, or ``"sync"``: this process); the results do not
    depend on which. ``progress(done, total)`` is called as runs finish. Returns a list of
    ConfigResult, configuration-major.
    """
    scenario = load_scenario(scenario_path)
    methods = methods or default_methods(scenario)
    names = list(configs or scenario.configs)
    tasks = [
        (str(scenario_path), name, seed * 100_000 + k, methods)
        for name in names
        for k in range(runs)
    ]
    with Engine(workers=workers, scheduler=scheduler) as engine:
        results = engine.map(reproduce_task, tasks, progress=progress)
    out = []
    for i, name in enumerate(names):
        cfg = scenario.configs[name]
        for m in methods:
            block = np.array([r[m] for r in results[i * runs : (i + 1) * runs]], float)
            out.append(
                ConfigResult(
                    name,
                    m,
                    cfg.paper_result,
                    cfg.full_target,
                    block[:, 0],
                    block[:, 1],
                    block[:, 2],
                    block[:, 3],
                    int(runs - block[:, 4].sum()),
                )
            )
    return out


def _grouped(results):
    groups = {}
    for r in results:
        groups.setdefault(r.name, {})[r.method] = r
    return groups


def format_table(results):
    """Table 4 beside the paper: mean (sd) of e_s (m) and e_o (deg) per configuration and method,
    the full method's targets, and its mean NEES (6 for a consistent covariance)."""
    groups = _grouped(results)
    methods = list(next(iter(groups.values())))
    head = f"{'config':<9} {'Table 4':>12}"
    for m in methods:
        head += f" | {m + ' e_s m (sd)':>19} {'e_o deg (sd)':>15}"
    head += f" | {'target':>12} | {'NEES':>5}"
    lines = [head, "-" * len(head)]
    for name, by in groups.items():
        r0 = next(iter(by.values()))
        ps, po = r0.paper or (np.nan, np.nan)
        line = f"{name:<9} {ps:>5.2f} /{po:>5.2f}"
        for m in methods:
            r = by[m]
            line += (
                f" | {r.e_s.mean():>10.3f} ({r.e_s.std():.3f}) {r.e_o.mean():>7.3f} "
                f"({r.e_o.std():.3f})"
            )
        ts, to = r0.target or (np.nan, np.nan)
        last = by[methods[-1]]
        line += f" | {ts:>5.3f} /{to:>5.3f} | {np.nanmean(last.nees):>5.2f}"
        lines.append(line)
    return "\n".join(lines)


@removed_on_failure()
def write_table(results, out, meta):
    """Write table4.csv, table4.json (every run's errors) and table4.png into ``out``."""
    from .io.atomic import prepare_output_dir, write_text
    from .io.csvfile import write_csv
    from .io.solution import json_safe
    from .plots import monte_carlo_figure, save_figure

    out = prepare_output_dir(out)
    nan = (np.nan, np.nan)
    write_csv(
        out / "table4.csv",
        {
            "config": np.array([r.name for r in results], dtype=object),
            "method": np.array([r.method for r in results], dtype=object),
            "paper_e_s_m": np.array([(r.paper or nan)[0] for r in results], float),
            "paper_e_o_deg": np.array([(r.paper or nan)[1] for r in results], float),
            "mean_e_s_m": np.array([r.e_s.mean() for r in results]),
            "sd_e_s_m": np.array([r.e_s.std() for r in results]),
            "mean_e_o_deg": np.array([r.e_o.mean() for r in results]),
            "sd_e_o_deg": np.array([r.e_o.std() for r in results]),
            "mean_nees": np.array([np.nanmean(r.nees) for r in results]),
            "runs": np.array([len(r.e_s) for r in results], dtype=object),
            "failures": np.array([r.failures for r in results], dtype=object),
        },
    )
    doc = dict(
        meta,
        results=[
            {
                "config": r.name,
                "method": r.method,
                "paper": r.paper,
                "target": r.target,
                "e_s_m": r.e_s,
                "e_o_deg": r.e_o,
                "sigma_position_m": r.sigma_position,
                "nees": r.nees,
                "failures": r.failures,
            }
            for r in results
        ],
    )
    write_text(out / "table4.json", json.dumps(json_safe(doc), indent=1) + "\n")
    save_figure(monte_carlo_figure(results), out / "table4.png")
