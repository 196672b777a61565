"""Monte Carlo reproduction of the paper's Table 4: every configuration, N runs, e_s and e_o.

e_s = |p_opt - p_true| (m, eq. 11) and e_o = max(|d psi|, |d theta|, |d phi|) (deg, eq. 12),
averaged over the runs of each configuration (the paper's 50).
"""

import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from .estimate import SolveSettings, solve
from .frames import angle_diff_deg
from .prepare import prepare
from .scenario import load_scenario
from .simulate import simulate


@dataclass
class ConfigResult:
    name: str
    paper: tuple | None
    e_s: np.ndarray  # (runs,) m
    e_o: np.ndarray  # (runs,) deg
    sigma_ratio: np.ndarray  # (runs,) reported 3-D position sigma / e_s, for a consistency look
    failures: int


def run_one(scenario, config, seed, settings):
    """One Monte Carlo run: simulate, prepare, solve. Returns (e_s m, e_o deg, sigma3d m, ok)."""
    passes, truth, _ = simulate(scenario, config, seed)
    sol = solve(prepare(passes), settings)
    s = sol.by_id()[truth.ids[0]]
    e_s = float(np.linalg.norm(s.pose[:3] - truth.pose[0, :3]))
    e_o = float(np.abs(angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(truth.pose[0, 3:]))).max())
    return e_s, e_o, s.sigma_position_m, s.status not in ("failed",)


def _task(args):
    path, config, seed, settings = args
    return run_one(load_scenario(path), config, seed, settings)


def reproduce(
    scenario_path, runs=50, seed=0, workers=2, settings=None, progress=None, configs=None
):
    """Run every configuration of the scenario ``runs`` times; returns a list of ConfigResult.

    Run k of every configuration uses seed ``seed * 100_000 + k``. ``progress(done, total)`` is
    called as runs finish. The paper's estimator starts from the scenario's ``[solver]
    paper_start`` unless ``settings`` says otherwise.
    """
    scenario = load_scenario(scenario_path)
    if settings is None:
        start = scenario.solver.get("paper_start")
        settings = (
            SolveSettings(start="paper", paper_start=tuple(start)) if start else SolveSettings()
        )
    names = list(configs or scenario.configs)
    tasks = [
        (str(scenario_path), name, seed * 100_000 + k, settings)
        for name in names
        for k in range(runs)
    ]
    results = []
    if workers > 1:
        with ProcessPoolExecutor(workers) as pool:
            for k, r in enumerate(pool.map(_task, tasks, chunksize=2)):
                results.append(r)
                if progress:
                    progress(k + 1, len(tasks))
    else:
        for k, t in enumerate(tasks):
            results.append(_task(t))
            if progress:
                progress(k + 1, len(tasks))
    out = []
    for i, name in enumerate(names):
        block = np.array(results[i * runs : (i + 1) * runs], float)
        out.append(
            ConfigResult(
                name,
                scenario.configs[name].paper_result,
                block[:, 0],
                block[:, 1],
                block[:, 2] / block[:, 0],
                int(runs - block[:, 3].sum()),
            )
        )
    return out


def format_table(results):
    """Table 4 beside the paper: mean (and standard deviation) of e_s and e_o per configuration."""
    head = (
        f"{'config':<10} {'paper e_s m':>11} {'paper e_o deg':>13} {'e_s m (sd)':>16} "
        f"{'e_o deg (sd)':>16} {'d e_s':>7} {'d e_o':>7} {'runs':>5}"
    )
    lines = [head, "-" * len(head)]
    for r in results:
        ps, po = r.paper if r.paper else (np.nan, np.nan)
        lines.append(
            f"{r.name:<10} {ps:>11.2f} {po:>13.2f} "
            f"{r.e_s.mean():>8.3f} ({r.e_s.std():.3f}) {r.e_o.mean():>8.3f} "
            f"({r.e_o.std():.3f}) {r.e_s.mean() - ps:>+7.3f} {r.e_o.mean() - po:>+7.3f} "
            f"{len(r.e_s):>5}"
        )
    return "\n".join(lines)


def write_table(results, out, meta):
    """Write table4.csv, table4.json (every run's errors) and table4.png into ``out``."""
    from .io.atomic import prepare_output_dir, write_text
    from .io.csvfile import write_csv
    from .io.solution import _clean
    from .plots import monte_carlo_figure, save_figure

    out = prepare_output_dir(out)
    nan = (np.nan, np.nan)
    write_csv(
        out / "table4.csv",
        {
            "config": np.array([r.name for r in results], dtype=object),
            "paper_e_s_m": np.array([(r.paper or nan)[0] for r in results], float),
            "paper_e_o_deg": np.array([(r.paper or nan)[1] for r in results], float),
            "mean_e_s_m": np.array([r.e_s.mean() for r in results]),
            "sd_e_s_m": np.array([r.e_s.std() for r in results]),
            "mean_e_o_deg": np.array([r.e_o.mean() for r in results]),
            "sd_e_o_deg": np.array([r.e_o.std() for r in results]),
            "runs": np.array([len(r.e_s) for r in results], dtype=object),
            "failures": np.array([r.failures for r in results], dtype=object),
        },
    )
    doc = dict(
        meta,
        configs=[
            {
                "name": r.name,
                "paper": r.paper,
                "e_s_m": r.e_s,
                "e_o_deg": r.e_o,
                "failures": r.failures,
            }
            for r in results
        ],
    )
    write_text(out / "table4.json", json.dumps(_clean(doc), indent=1) + "\n")
    save_figure(monte_carlo_figure(results), out / "table4.png")
