"""Fisher-information prediction against the Monte Carlo spread in the paper's settings (issue 4,
item 1), printed, not asserted: for each configuration of scenarios/paper.toml, the predicted
1-sigma of each pose component (the scenario's two crossing lines at their speed, the pass's
noise figures) against the root-mean-square error of RUNS simulate + solve runs (every error of
the paper's model, systematic ones included).

Run: ``python benchmarks/fisher_vs_mc.py [RUNS]`` (about a minute per configuration at 30 runs).
"""

import sys
import warnings
from pathlib import Path

import numpy as np

from arraycal.api import solve_passes
from arraycal.data import Layout
from arraycal.fisher import line_information, predict
from arraycal.scenario import load_scenario
from arraycal.settings import Survey
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def main(runs):
    sc = load_scenario(ROOT / "scenarios" / "paper.toml")
    legs = [leg for p in sc.passes for leg in p.legs if leg.coil_on]
    lines = [(leg.start_m[:2], leg.end_m[:2]) for leg in legs]
    speed = float(
        np.mean(
            [np.hypot(*np.subtract(leg.end_m, leg.start_m)[:2]) / leg.duration_s for leg in legs]
        )
    )
    layout = Layout(list(sc.sensor_ids), sc.sensor_pose.copy(), np.full((1, 2), np.nan))
    head = "ratio rms error / predicted sigma: x y z heading pitch roll"
    print(f"{'config':<9} {head:<62} pred 3-D")
    for name, cfg in sc.configs.items():
        errs, pred = [], None
        for seed in range(runs):
            passes, truth, _ = simulate(sc, cfg, seed)
            if pred is None:
                survey = Survey(sc.coil, sc.current_A, passes[0].noise, speed, cfg.sensor_hz)
                info = line_information(
                    lines, layout.ids, layout.pose, survey, pass_name=passes[0].name
                )
                pred = predict(info, layout)
            s = solve_passes(passes).sensors[0]
            e = s.pose - truth.pose[0]
            e[3:] = (e[3:] + np.pi) % (2 * np.pi) - np.pi
            errs.append(e)
        ratio = np.sqrt(np.mean(np.square(errs), axis=0)) / pred.sigma[0]
        print(
            f"{name:<9} "
            + " ".join(f"{r:6.2f}" for r in ratio)
            + f"{'':<20} {pred.sigma_position_m[0]:.4f} m"
        )


if __name__ == "__main__":
    warnings.simplefilter("ignore")
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 30)
