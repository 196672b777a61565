"""Convergence from no prior, printed, not asserted: sensors anywhere under the paper's tracks, any
attitude.

Each run puts one sensor at a random position along either crossing track of
``scenarios/paper.toml`` (up to 10 m off it, 8-60 m below it), heading 0-360 deg and tilt up to
30 deg in any direction, simulates it with all the paper's errors (configurations L-L(5),
H-H(5), H-L(5) in turn) and solves it with no layout. A run counts as found when IPOPT
converged and the error is consistent with the reported covariance (NEES under 27.9, the
chi-square(6) 99.99 % point): a wrong minimum would be many sigma away.

Run: ``python benchmarks/convergence.py [runs]`` (240 runs: about 20 s on the 2-core machine).
"""

import sys
import tomllib
import warnings
from pathlib import Path

import numpy as np

from arraycal.arrays import sensor_under_diagonals
from arraycal.estimate import solve
from arraycal.prepare import prepare
from arraycal.reproduce import pose_errors
from arraycal.scenario import _merge, scenario_from_dict
from arraycal.simulate import simulate

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.toml"
CONFIGS = ("L-L(5)", "H-H(5)", "H-L(5)")
NEES_LIMIT = 27.86  # chi-square(6) 99.99 %


def main(runs=240):
    warnings.simplefilter("ignore")
    base = tomllib.loads(PAPER.read_text())
    rng = np.random.default_rng(7)
    found, weak, worst = 0, 0, 0.0
    for k in range(runs):
        sensor = sensor_under_diagonals(rng, k, half_m=45.0, off_m=10.0, depth_m=(8.0, 60.0))
        sc = scenario_from_dict(_merge(base, {"sensors": [sensor]}), PAPER)
        passes, truth, _ = simulate(sc, CONFIGS[k % 3], seed=1000 + k)
        sol = solve(prepare(passes))
        s = sol.sensors[0]
        e_s, e_o, nees = pose_errors(s, truth.pose[0])
        ok = sol.converged and np.isfinite(nees) and nees < NEES_LIMIT
        found += ok
        weak += s.status == "weak"
        worst = max(worst, nees if np.isfinite(nees) else np.inf)
        if not ok:
            print(f"  not found: {sensor} {CONFIGS[k % 3]}: {e_s:.3f} m, {e_o:.3f} deg, {s.status}")
    print(
        f"{found}/{runs} found from no prior ({weak} reported weak: sigma above the target, deep "
        f"or off the tracks); largest NEES {worst:.1f}"
    )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 240)
