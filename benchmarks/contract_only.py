"""Table 4's full method on passes that carry the file contract alone, printed, not asserted.

An independent simulator that follows ``docs/formats.md`` writes no ``[noise]`` table (an
arraycal extension) into pass.toml: the solver then knows neither the sensor noise nor the
navigation noise and estimates both from the residuals, with the equipment priors at their
defaults (the paper's low grade). Each configuration of ``scenarios/paper.toml`` is simulated as
in ``arraycal reproduce`` (same seeds), its passes stripped of their noise figures, and solved.

Run: ``python benchmarks/contract_only.py [runs]`` (50 runs: about 40 s on the 2-core machine).
"""

import multiprocessing
import sys
import warnings
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace
from pathlib import Path

import numpy as np

from arraycal.api import solve_passes
from arraycal.noise import NoiseSpec
from arraycal.reproduce import pose_errors
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"


def run(args):
    config, seed = args
    warnings.simplefilter("ignore")
    passes, truth, _ = simulate(load_scenario(PAPER), config, seed)
    passes = [replace(p, noise=NoiseSpec()) for p in passes]  # what the contract carries
    sensor = solve_passes(passes, SolveSettings()).sensors[0]
    return pose_errors(sensor, truth.pose[0])


def main(runs=50):
    scenario = load_scenario(PAPER)
    print(f"{'config':<9} {'e_s m':>7} {'e_o deg':>8} {'target':>14} {'NEES':>6}  ({runs} runs)")
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(2, context) as pool:
        for name, cfg in scenario.configs.items():
            r = np.array(list(pool.map(run, [(name, k) for k in range(runs)])))
            ts, to = cfg.full_target or (np.nan, np.nan)
            print(
                f"{name:<9} {r[:, 0].mean():7.4f} {r[:, 1].mean():8.4f} "
                f"{ts:6.3f} /{to:6.3f} {np.nanmean(r[:, 2]):6.2f}",
                flush=True,
            )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 50)
