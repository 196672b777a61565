"""Backgrounds that drift, a monitor far away, no monitor (issue 13): twin experiments on the
24-sensor array (``scenarios/array24.toml``), each departure drawn by the simulator and solved
through ``solve_passes``, against the same survey in the paper's world; and the pieces
(``arraycal.backgrounds``) against closed forms."""

import dataclasses
import warnings

import numpy as np
import pytest

from arraycal import fluctuation
from arraycal.backgrounds import piecewise, smooth, window_labels
from arraycal.rounds import solve_passes
from arraycal.scenario import load_scenario
from arraycal.settings import SolveSettings
from arraycal.simulate import simulate

from .conftest import ROOT, scenario

SEED = 3


def array24(tmp_path, text=""):
    path = tmp_path / "case.toml"
    path.write_text(
        f'format = "arraycal-scenario/1"\nbase = "{ROOT / "scenarios" / "array24.toml"}"\n'
        f'name = "case"\n{text}'
    )
    return load_scenario(path)


def run(sc, *, settings=None, monitor=True):
    passes, truth, layout = simulate(sc, seed=SEED, noise_seed=1)
    if not monitor:
        passes = [dataclasses.replace(p, monitor=None) for p in passes]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = solve_passes(passes, settings, layout)
    return sol, truth


def errors(sol, truth):
    """Mean position error (m), mean NEES (6 dof) and the sensors outside 3 sigma, status ok."""
    at = dict(zip(truth.ids, truth.pose))
    e, nees, outside = [], [], 0
    for s in sol.sensors:
        d = s.pose - at[s.sensor_id]
        d[3:] = (d[3:] + np.pi) % (2 * np.pi) - np.pi
        e.append(np.linalg.norm(d[:3]))
        if np.all(np.isfinite(s.cov)):
            n = float(d @ np.linalg.solve(s.cov, d))
            nees.append(n)
            outside += s.status == "ok" and n > 22.46  # chi-square(6) 0.999
    return float(np.mean(e)), float(np.mean(nees)), outside


def honest(nees, outside, clean):
    """Sigmas as honest as the same survey's in the paper's world (whose own mean NEES, one
    run of 24 sensors, is 6 within its noise): NEES within 30 % of it, and at most one sensor
    (one in 24; the clean run may have one too) outside 3 sigma and not flagged."""
    return nees < 1.3 * clean[1] and outside <= max(1, clean[2])


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    return errors(*run(array24(tmp_path_factory.mktemp("clean"))))


def test_a_drifting_background_is_followed_and_reported(tmp_path, clean):
    sc = array24(
        tmp_path, "[sensor_drift]\noffset_rate_nT_per_h = 4.0\nrandom_walk_nT_per_sqrt_h = 1.0\n"
    )
    sol, truth = run(sc)
    err, nees, outside = errors(sol, truth)
    paper_like = errors(*run(sc, settings=SolveSettings(fluctuation=False)))
    assert err < 1.5 * clean[0], (err, clean)
    assert honest(nees, outside, clean), (nees, outside, clean)
    assert paper_like[0] > 1.5 * err  # a constant background is wrong by much more
    rates = [np.linalg.norm(d.rate_nT_per_h) for s in sol.sensors for _, d in s.backgrounds]
    assert np.median(rates) > 2.0  # 4 nT/h per axis drawn: the report sees it


def test_a_distant_monitor_s_gain_and_lag_are_estimated(tmp_path, clean):
    sc = array24(tmp_path, "[monitor]\ngain = 1.1\nlag_s = 3.0\n")
    sol, truth = run(sc)
    t = sol.passes[0].fluctuation.transfer
    assert abs(t.lag_s - 3.0) < max(3 * t.lag_sigma_s, 0.01), (t.lag_s, t.lag_sigma_s)
    assert np.allclose(t.gain, 1.1, rtol=0.01), t.gain
    assert t.lag_determined and t.gain_determined
    err, nees, outside = errors(sol, truth)
    assert err < 1.5 * clean[0] and honest(nees, outside, clean), (err, clean, nees, outside)


def test_with_no_monitor_the_array_is_its_own(tmp_path, clean):
    sol, truth = run(array24(tmp_path), monitor=False)
    assert {p.fluctuation.source for p in sol.passes} == {"array"}
    err, nees, outside = errors(sol, truth)
    assert err < 1.5 * clean[0] and honest(nees, outside, clean), (err, clean, nees, outside)
    assert {s.status for s in sol.sensors} <= {"ok", "weak"}


def test_one_sensor_without_a_monitor_is_said_to_be_too_few():
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=2)
    p = dataclasses.replace(passes[0], monitor=None)
    pf = fluctuation.estimate(p)
    assert pf.source == "none" and "too small to be its own monitor" in pf.note
    with pytest.warns(UserWarning, match="too small to be its own monitor"):
        solve_passes([p])


def test_window_labels_number_the_runs_long_enough():
    off = np.array([1, 1, 1, 1, 1, 0, 0, 1, 1, 0, 1, 1, 1, 1, 1, 1], bool)
    assert window_labels(off).tolist() == [0] * 5 + [-1] * 5 + [1] * 6


def test_the_smoothed_background_is_the_straight_line_without_a_walk():
    rng = np.random.default_rng(0)
    t = np.linspace(0.0, 3600.0, 12)
    line = np.outer(t / 3600.0, [2.0, -1.0, 0.5]) + [10.0, 20.0, 30.0]
    v = line + 0.01 * rng.standard_normal(line.shape)
    level, rate, q = smooth(t, v, np.full(t.size, 1e-4))
    fit = np.polyfit(t / 3600.0, v, 1)
    assert q == 0.0
    np.testing.assert_allclose(rate, fit[0], atol=1e-9)
    np.testing.assert_allclose(level, fit[1] + np.outer(t / 3600.0, fit[0]), atol=1e-9)


def test_a_walking_background_is_followed_window_by_window():
    rng = np.random.default_rng(1)
    t = np.linspace(0.0, 3600.0, 30)
    walk = np.cumsum(rng.standard_normal((t.size, 3)), axis=0)  # 1 nT a step: a wild walk
    level, _, q = smooth(t, walk, np.full(t.size, 1e-4))
    assert q > 0 and np.abs(level - walk).max() < 0.05


def test_the_background_joins_its_knots_by_straight_lines():
    knots_t = np.array([0.0, 10.0, 30.0])
    knots_v = np.array([[0.0, 0, 0], [10, 0, 0], [10, 20, 0]], float)
    got = piecewise(np.array([-5.0, 5.0, 20.0, 40.0]), knots_t, knots_v)
    np.testing.assert_allclose(got, [[0, 0, 0], [5, 0, 0], [10, 10, 0], [10, 20, 0]])
