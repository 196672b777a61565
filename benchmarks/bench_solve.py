"""Speed of the joint solve (issue 3), printed, not asserted.

1. 100 sensors (10 x 10 grid at 25 m, depths 20-40 m), two passes at 5 Hz (north-south lines
   over the columns, then east-west over the rows), paper's H-H(5) equipment: the joint NLP
   (method full, and method paper) against the same data solved sensor by sensor with
   scipy.optimize.least_squares and finite-difference Jacobians, the paper's model in numpy:
   what a user would write from the paper. Same starting points for all.
2. The joint solve at 25, 50, 100 and 200 sensors: how wall time grows.
3. The joint solve of 25 sensors on casadi's virtual machine (no C compiler).

Run: ``python benchmarks/bench_solve.py`` (about two minutes on the 2-core machine).
"""

import os
import sys
import tempfile
import time
import tomllib
import warnings
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

from arraycal.arrays import grid_array, grid_lines, line_pass
from arraycal.estimate import solve
from arraycal.frames import angle_diff_deg, world2body_matrix
from arraycal.kernels import Kernels, blas_single_threaded
from arraycal.model import CoilGeometry, predict_coil_field
from arraycal.nlp import kernels
from arraycal.prepare import prepare
from arraycal.reproduce import pose_errors
from arraycal.scenario import _merge, scenario_from_dict
from arraycal.search import search_start
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]


def grid_scenario(nx, ny):
    base = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
    sensors = grid_array(nx, ny, seed=7)
    p1 = line_pass("pass1", grid_lines(nx, ny, along="y"))
    p2 = line_pass("pass2", grid_lines(nx, ny, along="x"), start_time_s=100_000.0)
    data = _merge(base, {"sensors": sensors, "passes": [p1, p2]})
    return scenario_from_dict(data, ROOT / "scenarios" / "paper.toml")


def residual_numpy(pose, obs):
    """The paper's eq. 9-10 residual for one sensor, numpy, all its observation blocks."""
    out = []
    for o in obs:
        b = predict_coil_field(pose, o.coil_pose, o.ampere_turns, CoilGeometry())
        out.append((b + o.dmon_nT @ world2body_matrix(*pose[3:]).T - o.b_nT).ravel())
    return np.concatenate(out)


def sensor_by_sensor(obs_by_sensor, starts):
    poses = {}
    for sid, obs in obs_by_sensor.items():
        r = least_squares(
            residual_numpy,
            starts[sid],
            args=(obs,),
            method="lm",
            x_scale=[10, 10, 10, 1, 1, 1],
            xtol=1e-10,
            ftol=1e-10,
        )
        poses[sid] = r.x
    return poses


def pose_errors_of(p, t):
    """(position error m, largest angle error deg) of a pose (6,) m/rad against the truth."""
    d = angle_diff_deg(np.degrees(p[3:]), np.degrees(t[3:]))
    return np.linalg.norm(p[:3] - t[:3]), np.abs(d).max()


def timed(label, func, *args):
    t = time.perf_counter()
    out = func(*args)
    dt = time.perf_counter() - t
    print(f"  {label:<58} {dt:8.2f} s", flush=True)
    return out, dt


def compile_time():
    """Seconds to generate and compile the kernels into an empty cache (first use)."""
    functions = list(kernels(CoilGeometry()).functions.values())
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["ARRAYCAL_CACHE"] = tmp
        t = time.perf_counter()
        Kernels(functions)
        dt = time.perf_counter() - t
        del os.environ["ARRAYCAL_CACHE"]
    return dt


def main(sizes=(25, 50, 100, 200)):
    warnings.simplefilter("ignore")
    print(f"0. compiling the model kernels into an empty cache: {compile_time():.2f} s")
    print("1. 100 sensors, two passes at 5 Hz, H-H(5)")
    sc = grid_scenario(10, 10)
    passes, truth, layout = simulate(sc, "H-H(5)", seed=1)
    obs = prepare(passes)
    print(f"  {len(obs)} observation blocks, {sum(len(o) for o in obs)} coil-on samples")
    by_sensor = {}
    for o in obs:
        by_sensor.setdefault(o.sensor_id, []).append(o)

    def search_all():
        with blas_single_threaded():  # as inside solve()
            return {s: search_start(v) for s, v in by_sensor.items()}

    starts, t_start = timed("starting poses (grid search + Wahba, all sensors)", search_all)
    # the joint solves below repeat this search inside solve()
    sol_full, t_full = timed(
        "joint NLP, method full (includes the search)", solve, obs, SolveSettings(), layout
    )
    sol_paper, t_paper = timed(
        "joint NLP, method paper (includes the search)",
        solve,
        obs,
        SolveSettings(method="paper"),
        layout,
    )
    win = {
        s: [
            o.subset(
                np.hypot(o.coil_pose[:, 0] - starts[s][0], o.coil_pose[:, 1] - starts[s][1])
                <= max(40.0, 2.0 * (np.mean(o.coil_pose[:, 2]) - starts[s][2]))
            )
            for o in v
        ]
        for s, v in by_sensor.items()
    }
    poses, t_ls = timed(
        "sensor by sensor, least_squares + finite differences (same starts, windows)",
        sensor_by_sensor,
        win,
        starts,
    )
    nominal = {
        sid: np.concatenate([layout.pose[layout.index()[sid], :3], np.zeros(3)])
        for sid in by_sensor
    }
    poses_all, t_all = timed(
        "the same on all samples, from the layout (what a user of the paper writes)",
        sensor_by_sensor,
        by_sensor,
        nominal,
    )
    e_all = np.array(
        [pose_errors_of(poses_all[s], truth.pose[truth.ids.index(s)]) for s in truth.ids]
    )
    print(
        f"  mean error, least_squares on all samples: {e_all[:, 0].mean():.4f} m, "
        f"{e_all[:, 1].mean():.4f} deg"
    )
    for name, get in (
        ("full", lambda s: sol_full.by_id()[s]),
        ("paper", lambda s: sol_paper.by_id()[s]),
    ):
        e = np.array([pose_errors(get(s), truth.pose[truth.ids.index(s)])[:2] for s in truth.ids])
        print(f"  mean error, joint {name:<5}: {e[:, 0].mean():.4f} m, {e[:, 1].mean():.4f} deg")
    e = np.array([pose_errors_of(poses[s], truth.pose[truth.ids.index(s)]) for s in truth.ids])
    print(f"  mean error, least_squares: {e[:, 0].mean():.4f} m, {e[:, 1].mean():.4f} deg")
    print(
        f"  ratio least_squares on all samples from the layout / joint: "
        f"{t_all / t_paper:.2f} (paper), {t_all / t_full:.2f} (full)"
    )
    print(
        f"  ratio (search + least_squares on the windows) / joint: "
        f"{(t_start + t_ls) / t_paper:.2f} (paper), {(t_start + t_ls) / t_full:.2f} (full)"
    )

    print("2. joint solve (method full) against array size, two passes at 5 Hz")
    base = None
    for n in sizes:
        nx = int(np.sqrt(n))
        ny = n // nx
        sc = grid_scenario(nx, ny)
        passes, truth, layout = simulate(sc, "H-H(5)", seed=2)
        obs = prepare(passes)
        t = time.perf_counter()
        solve(obs, SolveSettings(), layout)
        dt = time.perf_counter() - t
        base = base or dt / (nx * ny)
        print(
            f"  {nx * ny:4d} sensors, {sum(len(o) for o in obs):7d} samples: {dt:8.2f} s "
            f"({dt / (nx * ny):.3f} s per sensor, x{dt / (nx * ny) / base:.2f} of the smallest)",
            flush=True,
        )
    print("3. without a C compiler (casadi's virtual machine), 25 sensors")
    os.environ["ARRAYCAL_COMPILE"] = "0"
    kernels.cache_clear()
    passes, truth, layout = simulate(grid_scenario(5, 5), "H-H(5)", seed=2)
    timed("joint NLP, method full", solve, prepare(passes), SolveSettings(), layout)


if __name__ == "__main__":
    main(tuple(int(a) for a in sys.argv[1:]) or (25, 50, 100, 200))
