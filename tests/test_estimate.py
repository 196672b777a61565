"""The estimator as twin experiments: simulate with a known truth, solve, assert the recovery."""

from dataclasses import replace

import numpy as np
import pytest

from arraycal.estimate import solve
from arraycal.frames import angle_diff_deg
from arraycal.prepare import prepare
from arraycal.problem import Problem, reading_sigma
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

from .conftest import noise_free, noise_only, scenario


def errors(sol, truth):
    """Per sensor: position error vector (m) and angle errors (deg), in truth order."""
    by = sol.by_id()
    out = []
    for sid, t in zip(truth.ids, truth.pose):
        s = by[sid]
        out.append((s.pose[:3] - t[:3], angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(t[3:]))))
    return out


@pytest.mark.parametrize("start", ["search", "paper"])
def test_noise_free_twin_recovers_the_truth(start):
    sc = scenario(noise_free)
    passes, truth, _ = simulate(sc, "L-L(5)", seed=0)
    sol = solve(prepare(passes), SolveSettings(start=start))
    assert sol.return_status in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
    ((dp, da),) = errors(sol, truth)
    assert np.abs(dp).max() < 1e-6
    assert np.abs(da).max() < 1e-5
    assert sol.sensors[0].rms_nT < 1e-6


@pytest.mark.parametrize("method", ["paper", "full"])
def test_noisy_run_is_within_3_sigma_and_sigma_matches_the_monte_carlo_spread(method):
    sc = scenario(noise_only)
    errs, sigmas = [], []
    for seed in range(30):
        passes, truth, _ = simulate(sc, "L-L(5)", seed=seed)
        sol = solve(prepare(passes), SolveSettings(method=method))
        ((dp, da),) = errors(sol, truth)
        s = sol.sensors[0]
        e = np.concatenate([dp, np.radians(da)])
        errs.append(e)
        sigmas.append(s.sigma)
    errs, sigmas = np.array(errs), np.array(sigmas)
    assert np.all(np.abs(errs[0]) < 3 * sigmas[0])  # a single noisy run lands within 3 sigma
    spread = errs.std(axis=0)
    ratio = sigmas.mean(axis=0) / spread
    assert np.all((ratio > 0.5) & (ratio < 2.0)), ratio
    # and at most a few of 180 components outside 3 sigma
    assert (np.abs(errs) > 3 * sigmas).sum() <= 3


def many_sensor_scenario(d, n=12, seed=5):
    """n sensors scattered within 12 m of the paper's two tracks, depths 20-40 m, any attitude."""
    rng = np.random.default_rng(seed)
    sensors = []
    for k in range(n):
        s = rng.uniform(-40, 40)
        off = rng.uniform(-12, 12)
        diag = (1, 1) if k % 2 == 0 else (1, -1)
        x = s + off / np.sqrt(2) * diag[1]
        y = s * diag[1] - off / np.sqrt(2)
        sensors.append(
            {
                "id": f"MAG-{k:02d}",
                "x_m": x,
                "y_m": y,
                "z_m": -rng.uniform(20, 40),
                "heading_deg": rng.uniform(0, 360),
                "pitch_deg": rng.uniform(-20, 20),
                "roll_deg": rng.uniform(-20, 20),
            }
        )
    d["sensors"] = sensors


def test_many_sensors_in_one_nlp_noise_free():
    sc = scenario(lambda d: (noise_free(d), many_sensor_scenario(d)))
    passes, truth, _ = simulate(sc, "H-H(5)", seed=0)
    sol = solve(prepare(passes))
    assert len(sol.sensors) == 12 and sol.converged
    for dp, da in errors(sol, truth):
        assert np.abs(dp).max() < 1e-5
        assert np.abs(da).max() < 1e-4


def test_many_sensors_with_the_paper_errors():
    sc = scenario(many_sensor_scenario)
    passes, truth, _ = simulate(sc, "H-H(5)", seed=1)
    sol = solve(prepare(passes))
    assert sol.converged
    for (dp, da), s in zip(errors(sol, truth), sol.sensors):
        assert np.linalg.norm(dp) < 0.1, s.sensor_id
        assert np.abs(da).max() < 0.3, s.sensor_id


def test_sensor_far_from_every_line_is_unobservable():
    def far(d):
        d["sensors"].append({"id": "FAR", "x_m": 600.0, "y_m": -500.0, "z_m": -30.0})

    sc = scenario(far)
    passes, truth, layout = simulate(sc, "H-H(5)", seed=2)
    sol = solve(prepare(passes))
    by = sol.by_id()
    assert by["S1"].status == "ok"
    assert by["FAR"].status == "unobservable"
    assert np.all(np.isnan(by["FAR"].sigma))


def test_layout_sensor_without_data_is_reported_unobservable():
    sc = scenario()
    passes, truth, layout = simulate(sc, "H-H(5)", seed=2)
    layout.ids.append("GHOST")
    layout.pose = np.vstack([layout.pose, [0, 0, -20, np.nan, np.nan, np.nan]])
    layout.sigma_hz_m = np.vstack([layout.sigma_hz_m, [1, 1]])
    sol = solve(prepare(passes), SolveSettings(start="layout"), layout)
    assert sol.by_id()["GHOST"].status == "unobservable"
    assert sol.by_id()["GHOST"].samples == 0
    assert sol.by_id()["S1"].status == "ok"


def test_two_passes_combine_each_with_its_own_background():
    def split(d):  # the paper's two tracks as two passes, hours apart, with their own biases
        legs = d["passes"][0]["legs"]
        d["passes"] = [
            {"name": "a", "start_time_s": 0.0, "legs": legs[:2] + [legs[2]]},
            {"name": "b", "start_time_s": 7200.0, "legs": [legs[2]] + legs[3:] + [legs[2]]},
        ]

    passes, truth, _ = simulate(scenario(split), "H-H(5)", seed=9)
    assert [p.name for p in passes] == ["a", "b"]
    both = solve(prepare(passes))
    one = solve(prepare(passes[:1]))
    s = both.sensors[0]
    assert s.passes == ["a", "b"] and s.samples > one.sensors[0].samples
    assert [p.pass_name for p in both.passes] == ["a", "b"]
    ((dp, da),) = errors(both, truth)
    assert np.linalg.norm(dp) < 0.05 and np.abs(da).max() < 0.15
    assert s.sigma_position_m < one.sensors[0].sigma_position_m


def test_the_monitors_noise_is_part_of_each_readings_noise():
    """The subtracted fluctuation carries the monitor's noise into every residual: left out of
    the weights, ``arraycal reproduce --runs 200 --seed 1`` gave H-H(100) a mean NEES of 7.0,
    above the 95 % band 5.5-6.5 (now 6.1)."""
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=0)
    o = prepare(passes)[0]
    assert o.noise.monitor_nT == pytest.approx(0.1 / np.sqrt(3))  # simulated uniform +-0.1 nT
    assert reading_sigma(o.noise, o.has_monitor) == pytest.approx(np.hypot(0.1, 0.1 / np.sqrt(3)))
    assert reading_sigma(o.noise, False) == 0.1
    assert reading_sigma(replace(o.noise, sensor_nT=None), True) is None
    problem = Problem.build([o], SolveSettings())
    assert problem.sensor_reading_sigma(0) == reading_sigma(o.noise, True)


def test_the_acceptable_level_is_a_converged_solution(monkeypatch):
    """IPOPT's usual stop here is Solved_To_Acceptable_Level (the objective stops changing in
    floating point before the gradient reaches tol); driven on to tol (Solve_Succeeded), the
    poses move by a negligible fraction of their sigma, as the README says."""
    import casadi

    from arraycal import joint
    from arraycal.api import solve_passes

    passes, _, _ = simulate(scenario(), "H-H(5)", seed=1)
    loose = solve_passes(passes)
    assert loose.return_status == "Solved_To_Acceptable_Level"
    nlpsol = casadi.nlpsol

    def strict(name, solver, problem, opts):
        return nlpsol(name, solver, problem, {**opts, "ipopt.acceptable_iter": 0})

    monkeypatch.setattr(joint.ca, "nlpsol", strict)
    tight = solve_passes(passes)
    assert tight.return_status == "Solve_Succeeded"
    assert tight.iterations > loose.iterations
    (a,), (b,) = loose.sensors, tight.sensors
    assert np.abs((a.pose - b.pose) / a.sigma).max() < 1e-6
    np.testing.assert_allclose(a.sigma, b.sigma, rtol=1e-5)


def test_given_a_function_the_solve_lets_the_samples_it_does_not_keep_go(monkeypatch):
    """Once windowed, a solve holds no prepared observation of its own (400 sensors: 0.5 GB
    of readings the joint solve does not use): by the time the joint samples are made, every
    prepared reading is gone, and ``rounds`` hands them over so."""
    import weakref

    from arraycal import estimate
    from arraycal.rounds import solve_passes

    passes, _, _ = simulate(scenario(noise_only), "L-L(5)", seed=2)
    made, alive = [], []

    def source():
        obs = prepare(passes)
        made.extend(weakref.ref(o.b_nT) for o in obs)
        return obs

    real = estimate.Samples

    def samples(*args, **kwargs):
        alive.append(sum(r() is not None for r in made))
        return real(*args, **kwargs)

    monkeypatch.setattr(estimate, "Samples", samples)
    solve(source)
    assert made and alive == [0]
    made.clear()
    monkeypatch.setattr("arraycal.rounds.prepare", lambda *a, **k: source())
    solve_passes(passes)
    assert made and alive[1:] and not any(alive[1:])
