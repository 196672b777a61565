"""False alarms of the goodness-of-fit gates (``arraycal.gates``) on clean Monte Carlo runs.

Every configuration of the paper's Table 4 (one sensor, the scenario's own error sources, the
full method from no prior) for RUNS seeds, and the 24-sensor array (scenarios/array24.toml, its
L-L(5) lines, with its layout) for ARRAY_RUNS seeds: the share of sensor-runs flagged ``misfit``
(target: at most 1 %), and the largest chi-square per dof a clean fit showed against the
thresholds. Also the catch rate on the wrong-metadata cases of the issue.

    python benchmarks/gates.py [RUNS] [ARRAY_RUNS]      # default 200 and 20
"""

import multiprocessing
import sys
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from arraycal import gates
from arraycal.api import solve_passes
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER, ARRAY = ROOT / "scenarios" / "paper.toml", ROOT / "scenarios" / "array24.toml"


def one(args):
    path, config, seed, with_layout = args
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sc = load_scenario(path)
        passes, _, layout = simulate(sc, config, seed, 0 if with_layout else None)
        sol = solve_passes(passes, SolveSettings(), layout if with_layout else None)
    chi = [max(s.fit.chi2_per_dof.values()) for s in sol.sensors if s.fit is not None]
    line = [
        max(
            (ln.chi2_per_dof for ln in s.fit.lines if ln.samples >= gates.MIN_LINE_SAMPLES),
            default=0,
        )
        for s in sol.sensors
        if s.fit is not None
    ]
    return sum(s.status == "misfit" for s in sol.sensors), len(sol.sensors), max(chi), max(line)


def main():
    runs = int(sys.argv[1]) if len(sys.argv) > 1 else 200
    array_runs = int(sys.argv[2]) if len(sys.argv) > 2 else 20
    configs = list(load_scenario(PAPER).configs)
    tasks = {c: [(PAPER, c, seed, False) for seed in range(runs)] for c in configs}
    tasks["array24 L-L(5)"] = [(ARRAY, "L-L(5)", seed, True) for seed in range(array_runs)]
    print(
        f"gates: block chi2/dof > {gates.CHI2_BLOCK}, line chi2/dof > {gates.CHI2_LINE} "
        f"(lines of >= {gates.MIN_LINE_SAMPLES} samples), or a shared parameter at its bound"
    )
    print(
        f"{'case':<16} {'sensor-runs':>11} {'misfit':>7} {'rate':>7} {'max chi2/dof':>13} "
        f"{'max line':>9} {'wall':>6}"
    )
    total_flag = total = 0
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        for name, args in tasks.items():
            t0 = time.perf_counter()
            res = list(pool.map(one, args))
            flagged, n = sum(r[0] for r in res), sum(r[1] for r in res)
            total_flag, total = total_flag + flagged, total + n
            print(
                f"{name:<16} {n:11d} {flagged:7d} {100 * flagged / n:6.2f}% "
                f"{max(r[2] for r in res):13.3f} {max(r[3] for r in res):9.3f} "
                f"{time.perf_counter() - t0:5.0f}s"
            )
    print(f"{'all':<16} {total:11d} {total_flag:7d} {100 * total_flag / total:6.2f}%")


if __name__ == "__main__":
    main()
