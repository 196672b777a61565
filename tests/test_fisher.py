"""Fisher information of planned lines: the estimator's own model and covariance, checked
against the solver on the same lines and against the Monte Carlo spread of simulate + solve."""

import dataclasses
import warnings

import numpy as np
import pytest

import arraycal.estimate as estimate
import arraycal.fisher as fisher
from arraycal.api import solve_passes
from arraycal.arrays import line_pass
from arraycal.data import Layout
from arraycal.fisher import line_information, predict, quick_cov
from arraycal.scenario import pass_plan
from arraycal.settings import GRADES, SolveSettings, Survey, Target
from arraycal.simulate import simulate

from .conftest import noise_free, noise_only, scenario

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")

OFF_S = 20.0
LINES = [((-100.0, -8.0), (100.0, 2.0)), ((4.0, 100.0), (-3.0, -100.0)), ((-80, -70), (70, 80))]


def small_array():
    pose = np.array(
        [
            [-5.0, -5.0, -30.0, 1.0, 0.1, 0.05],
            [12.0, 3.0, -24.0, 4.0, -0.1, 0.0],
            [-15.0, 14.0, -36.0, 2.5, 0.0, 0.12],
            [6.0, -18.0, -28.0, 0.3, 0.05, -0.1],
        ]
    )
    return Layout([f"S{k + 1}" for k in range(len(pose))], pose, np.tile([5.0, 3.0], (4, 1)))


def test_coarse_sums_match_every_sample():
    """The information sums on a coarser step (STEPS_PER_DEPTH) change no sigma by 1 %."""
    lay, survey = small_array(), Survey(noise=GRADES["low"])
    coarse = predict(line_information(LINES, lay.ids, lay.pose, survey), lay).sigma
    old = fisher.STEPS_PER_DEPTH
    try:
        fisher.STEPS_PER_DEPTH = 10_000  # every sample
        fine = predict(line_information(LINES, lay.ids, lay.pose, survey), lay).sigma
    finally:
        fisher.STEPS_PER_DEPTH = old
    np.testing.assert_allclose(coarse, fine, rtol=0.01)


def _straight_scenario(lay, modify):
    """The paper's scenario with the small array and straight level lines (no disturbances)."""
    sc = scenario(modify)
    table = line_pass("p1", LINES, 2.0, off_s=OFF_S)
    for leg in table["legs"]:
        for key in ("offset_sines", "heading_sines", "pitch_sines", "roll_sines"):
            leg.pop(key, None)
        leg["speed_jitter_mps"] = 0.0
    return dataclasses.replace(
        sc,
        sensor_ids=lay.ids,
        sensor_pose=lay.pose.copy(),
        passes=[pass_plan(table)],
        layout={"error_h_m": 0.0, "sigma_h_m": 5.0, "sigma_z_m": 3.0},
    )


def test_prediction_is_the_solvers_covariance_on_the_same_lines(monkeypatch):
    """Noise-free data along the lines: the solver's reported covariance at the truth is the
    Fisher prediction (one model, one weighting, one marginalisation), less what the solver
    adds for the navigation noise every sensor shares at an epoch (``arraycal.navcorr``),
    which the prediction, sensor by sensor, does not count (it changes the sensors' sigmas by a
    few per cent, either way: two sensors' errors at one epoch may pull apart)."""
    lay = small_array()

    sc = _straight_scenario(lay, noise_free)
    passes, truth, layout = simulate(sc, "L-L(5)", seed=0)
    noise = GRADES["low"]
    passes = [dataclasses.replace(p, noise=noise, sensor_lag_s=0.0) for p in passes]
    full = solve_passes(passes, SolveSettings(start="layout"), layout)
    monkeypatch.setattr(estimate, "with_epochs", lambda post, *args, **kwargs: post)
    sol = solve_passes(passes, SolveSettings(start="layout"), layout)
    survey = Survey(sc.coil, sc.current_A, noise, 2.0, 5.0)
    pred = predict(line_information(LINES, lay.ids, lay.pose, survey, pass_name="p1"), layout)
    for k, (s, f) in enumerate(zip(sol.sensors, full.sensors)):
        np.testing.assert_allclose(s.sigma, pred.sigma[k], rtol=0.05)
        np.testing.assert_allclose(f.sigma, s.sigma, rtol=0.1)
        assert np.any(np.abs(f.sigma / s.sigma - 1) > 1e-3)


def test_quick_cov_is_a_little_larger_than_the_joint_bound():
    lay, survey = small_array(), Survey(noise=GRADES["low"])
    info = line_information(LINES, lay.ids, lay.pose, survey)
    joint = predict(info, lay)
    for k in range(len(lay.ids)):
        m = fisher.sensor_prior_information(survey, lay.sigma_hz_m[k])
        m = m + sum(line[k][1] for line in info if k in line)
        q = np.sqrt(np.diag(quick_cov(m)))
        assert np.all(q >= joint.sigma[k] * (1 - 1e-6))
        assert np.all(q <= joint.sigma[k] * 1.5)


def test_quick_cov_judges_each_matrix_alone():
    """A stack's covariances are each matrix's alone, a matrix that is not positive definite
    among them too (numpy's Cholesky refuses the whole stack for it), and the pose block is
    the inverse's."""
    lay, survey = small_array(), Survey(noise=GRADES["low"])
    info = line_information(LINES, lay.ids, lay.pose, survey)
    prior = fisher.sensor_prior_information(survey, lay.sigma_hz_m[0])
    stack = np.array([prior + sum(ln[k][1] for ln in info if k in ln) for k in range(4)])
    # its smallest eigenvalue under min_information, its pivots not: kept by the pivots'
    # rule, alone or beside one that has no factor
    eps = 0.7 * SolveSettings.min_information
    edge = np.eye(len(prior))
    edge[0, 1] = edge[1, 0] = 1 - eps
    indefinite = np.eye(len(prior))
    indefinite[0, 1] = indefinite[1, 0] = 1.5
    stack = np.concatenate([stack, [indefinite], np.zeros_like(stack[:1]), [edge], stack[::-1]])
    got = quick_cov(stack)
    for m, c in zip(stack, got):
        assert np.array_equal(quick_cov(m), c, equal_nan=True)
    assert np.all(np.isnan(got[4:6])) and np.all(np.isfinite(got[:4])) and np.isfinite(got[6]).all()
    assert np.allclose(got[0], np.linalg.inv(stack[0])[:6, :6], rtol=1e-9, atol=0)


def test_along_line_takes_each_sensors_samples_within_its_reach():
    """The planned samples of several sensors made at once are those of each sensor alone, by
    a sample at every sixth of its depth from the line's start, short of its end, kept within
    its window's reach (the edge included)."""
    lay, survey = small_array(), Survey(noise=GRADES["low"])
    poses = fisher.nominal_pose(lay.pose)
    reach = np.array(
        [fisher.window_radius_m(survey.coil_z_m - p[2], SolveSettings()) for p in poses]
    )
    depth = survey.coil_z_m - poses[0, 2]
    edge = ((poses[0, 0] - 2 * depth, poses[0, 1]), (poses[0, 0] + 2 * depth, poses[0, 1]))
    for line in LINES + [edge]:
        got = fisher.along_line(
            line, range(4), lay.ids, poses, survey=survey, reach=reach * 1.000001
        )
        (x0, y0), (x1, y1) = line
        length = np.hypot(x1 - x0, y1 - y0)
        for k, (obs, weight) in enumerate(got):
            step = max(survey.step_m, (survey.coil_z_m - poses[k, 2]) / fisher.STEPS_PER_DEPTH)
            s = np.arange(0.0, length - 1e-6, step)
            xy = np.array([x0, y0]) + s[:, None] * np.array([x1 - x0, y1 - y0]) / length
            keep = np.hypot(*(xy - poses[k, :2]).T) <= reach[k] * 1.000001
            assert weight == pytest.approx(step / survey.step_m)
            if keep.sum() * step < 10 * survey.step_m:
                assert obs is None
                continue
            assert obs.sensor_id == lay.ids[k]
            np.testing.assert_allclose(obs.coil_pose[:, :2], xy[keep], rtol=0, atol=1e-9)
            np.testing.assert_allclose(obs.time_s, s[keep] / survey.speed_mps, atol=1e-9)
    assert got[0][0] is not None and len(got[0][0]) == 24  # the edge line: its start, not end


def test_line_information_cache_gives_the_same():
    """A planner's cache (``line_information(..., cache=)``) gives each pair's information as
    made afresh, a line asked for twice in one call included."""
    lay, survey = small_array(), Survey(noise=GRADES["low"])
    fresh = line_information(LINES + LINES[:1], lay.ids, lay.pose, survey)
    cache = {}
    line_information(LINES[1:], lay.ids, lay.pose, survey, cache=cache)
    got = line_information(LINES + LINES[:1], lay.ids, lay.pose, survey, cache=cache)
    assert [list(a) for a in got] == [list(a) for a in fresh] and got[0] and got[3]
    for a, b in zip(got, fresh):
        for k in a:
            assert np.array_equal(a[k][1], b[k][1])


def test_sensor_out_of_reach_has_no_prediction():
    lay = small_array()
    pose = np.vstack([lay.pose, [[500, 500, -30, 0, 0, 0]]])
    far = Layout(lay.ids + ["FAR"], pose, np.tile([5.0, 3.0], (5, 1)))
    pred = predict(line_information(LINES, far.ids, far.pose, Survey()), far)
    assert np.all(np.isnan(pred.cov[-1])) and not pred.meets(Target(0.05, 0.2))[-1]
    assert np.all(np.isfinite(pred.cov[:-1]))


def test_predicted_sigma_matches_monte_carlo_spread():
    """Noise-dominated settings (noise only, no systematic error): simulate + solve spread
    against the Fisher prediction, within 30 %, pooled over sensors and pose components."""
    lay = small_array()
    sc = _straight_scenario(lay, noise_only)
    z, pred = [], None
    for seed in range(12):
        passes, truth, layout = simulate(sc, "L-L(5)", seed=seed)
        if pred is None:  # the noise model the estimator is given (pass.toml's [noise])
            survey = Survey(sc.coil, sc.current_A, passes[0].noise, 2.0, 5.0)
            pred = predict(line_information(LINES, lay.ids, lay.pose, survey, pass_name="p1"), lay)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            sol = solve_passes(passes, SolveSettings(start="layout"), layout)
        for k, s in enumerate(sol.sensors):
            e = s.pose - truth.pose[k]
            e[3:] = (e[3:] + np.pi) % (2 * np.pi) - np.pi
            z.append(e / pred.sigma[k])
    ratio = np.sqrt(np.mean(np.square(z), axis=0))  # per component: spread / predicted sigma
    assert np.all((ratio > 0.7) & (ratio < 1.3)), ratio
