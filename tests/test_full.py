"""The full joint estimator as twin experiments: self-calibration, shared errors, weighting,
robustness, no prior needed, and a Monte Carlo check of the reported covariance (NEES)."""

import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from arraycal.api import solve_passes
from arraycal.arrays import sensor_under_diagonals
from arraycal.estimate import solve
from arraycal.noise import NoiseSpec
from arraycal.prepare import prepare
from arraycal.reproduce import pose_errors
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

from .conftest import ROOT, noise_free, scenario

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")


def test_noise_free_self_calibration_recovers_pose_and_axes():
    def errors_only_in_the_axes(d):
        noise_free(d)
        d["grades"]["mag"]["low"].update(scale_rel=0.005, orthogonality_deg=0.5)

    passes, truth, _ = simulate(scenario(errors_only_in_the_axes), "L-L(5)", seed=1)
    sol = solve(prepare(passes))
    s = sol.sensors[0]
    e_s, e_o, _ = pose_errors(s, truth.pose[0])
    assert e_s < 1e-5 and e_o < 1e-4
    # the overall scale is shared between the coil moment and the sensor axes: the products match
    dk = sol.moment_scale.value
    true = truth.sensor_errors["S1"]
    np.testing.assert_allclose((1 + s.calibration[:3]) * (1 + dk), 1 + true["scale"], atol=1e-6)
    np.testing.assert_allclose(s.calibration[3:], true["nonorth"], atol=1e-6)


def test_full_method_beats_the_paper_on_the_same_data():
    sc = scenario()
    e_paper, e_full = [], []
    for seed in range(8):
        passes, truth, _ = simulate(sc, "L-L(5)", seed=seed)
        obs = prepare(passes)
        e_paper.append(
            pose_errors(solve(obs, SolveSettings(method="paper")).sensors[0], truth.pose[0])[:2]
        )
        e_full.append(pose_errors(solve(obs).sensors[0], truth.pose[0])[:2])
    assert np.mean(e_full, axis=0)[0] < 0.75 * np.mean(e_paper, axis=0)[0]
    assert np.mean(e_full, axis=0)[1] < 0.75 * np.mean(e_paper, axis=0)[1]


def test_nees_is_inside_the_chi_square_band():
    """Mean NEES of the 6-D pose over runs, against the 95 % band of chi-square(6 runs) / runs."""
    sc, runs = scenario(), 30
    nees = []
    for seed in range(runs):
        passes, truth, _ = simulate(sc, "L-L(5)", seed=100 + seed)
        nees.append(pose_errors(solve(prepare(passes)).sensors[0], truth.pose[0])[2])
    lo, hi = chi2.ppf([0.025, 0.975], 6 * runs) / runs
    assert lo < np.mean(nees) < hi, (np.mean(nees), lo, hi)


def test_converges_from_no_prior_for_any_attitude():
    rng = np.random.default_rng(11)
    sensors = [sensor_under_diagonals(rng, k) for k in range(12)]
    for k, sensor in enumerate(sensors):
        passes, truth, _ = simulate(
            scenario(lambda d, s=sensor: d.update(sensors=[s])), "H-H(5)", seed=k
        )
        sol = solve(prepare(passes))
        e_s, e_o, nees = pose_errors(sol.sensors[0], truth.pose[0])
        assert sol.converged and e_s < 0.1 and e_o < 0.5, (sensor, e_s, e_o)


def test_spikes_are_downweighted():
    sc = scenario()
    passes, truth, _ = simulate(sc, "H-H(5)", seed=5)
    clean = pose_errors(solve(prepare(passes)).sensors[0], truth.pose[0])
    rng = np.random.default_rng(0)
    b = passes[0].sensors["S1"].b_nT
    hit = rng.choice(len(b), len(b) // 100, replace=False)
    b[hit] += rng.choice([-100.0, 100.0], (hit.size, 3))
    sol = solve(prepare(passes))
    s = sol.sensors[0]
    assert s.downweighted >= 3
    e_s, e_o, _ = pose_errors(s, truth.pose[0])
    assert e_s < 1.5 * clean[0] + 0.005 and e_o < 1.5 * clean[1] + 0.01
    plain = solve(prepare(passes), SolveSettings(robust=False)).sensors[0]
    assert pose_errors(plain, truth.pose[0])[0] > e_s


def test_clock_offset_is_estimated():
    sc = scenario(lambda d: d["sampling"].update(clock_offset_s=0.3))
    passes, truth, _ = simulate(sc, "H-H(5)", seed=3)
    sol = solve_passes(passes)
    tau = sol.pass_parameters("pass1").time_offset
    assert tau.determined and abs(tau.value + 0.3) < 3 * tau.sigma + 1e-3
    e_s, e_o, _ = pose_errors(sol.sensors[0], truth.pose[0])
    assert e_s < 0.05 and e_o < 0.15


@pytest.fixture(scope="module")
def array24():
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    passes, truth, layout = simulate(sc, "L-L(5)", seed=1)
    obs = prepare(passes)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return obs, truth, layout, solve(obs, layout=layout)


def test_array_every_sensor_within_its_3_sigma(array24):
    obs, truth, layout, sol = array24
    assert sol.converged and len(sol.sensors) == 24
    bound = chi2.ppf(0.9973, 6)  # the 6-D equivalent of 3 sigma
    for s in sol.sensors:
        e_s, e_o, nees = pose_errors(s, truth.pose[truth.ids.index(s.sensor_id)])
        assert s.status == "ok" and nees < bound, (s.sensor_id, e_s, e_o, nees)


def test_array_determines_the_shared_errors_better_than_any_single_sensor(array24):
    obs, truth, layout, sol = array24
    joint = sol.pass_parameters("pass1")
    assert all(v.determined for v in joint.parameters)
    keys = ["heading_bias", "pitch_bias", "roll_bias"]
    for key in keys:
        true = np.degrees(truth.nav_bias_rad["pass1"])[keys.index(key)]
        assert abs(getattr(joint, key).value - true) < 3 * getattr(joint, key).sigma
    for sid in truth.ids[::3]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            single = solve([o for o in obs if o.sensor_id == sid], layout=layout)
        for key in keys:
            single_sigma = getattr(single.pass_parameters("pass1"), key).sigma
            assert getattr(joint, key).sigma < single_sigma
    assert sol.moment_scale.sigma < 0.01


def test_navigation_noise_not_given_is_estimated_from_the_residuals():
    """A pass.toml with no [noise] (the file contract alone): the high-grade navigation noise
    is estimated rather than taken at the low-grade defaults, and the accuracy stays near what
    the figures would give (`benchmarks/contract_only.py`, 50 runs: 0.0138 m / 0.034 deg
    against 0.0217 / 0.060 with the defaults)."""
    sc = scenario()
    assumed = NoiseSpec(nav_position_m=0.05, nav_heading_deg=0.5, nav_attitude_deg=0.5)
    errs = {"estimated": [], "assumed": []}
    reading, estimates = np.hypot(0.1, 0.1 / np.sqrt(3)), []
    for seed in range(8):
        passes, truth, _ = simulate(sc, "H-H(5)", seed=seed)
        for name, noise in (("estimated", NoiseSpec()), ("assumed", assumed)):
            sol = solve_passes([replace(p, noise=noise) for p in passes], SolveSettings())
            errs[name].append(pose_errors(sol.sensors[0], truth.pose[0])[:2])
            estimated = sol.pass_parameters("pass1").navigation_noise.attitude_estimated
            assert estimated == (name == "estimated")
            if name == "estimated":  # with it the reading noise (sensor 0.1, monitor 0.058 nT)
                # one sensor's run: its part trades with the navigation part by up to ~25 %
                assert sol.sensors[0].noise_nT == pytest.approx(reading, rel=0.25)
                estimates.append(sol.sensors[0].noise_nT)
    assert np.mean(estimates) == pytest.approx(reading, rel=0.1)  # and over the runs, closely
    e, a = np.mean(errs["estimated"], axis=0), np.mean(errs["assumed"], axis=0)
    assert e[0] < 0.8 * a[0] and e[1] < 0.8 * a[1], (e, a)
