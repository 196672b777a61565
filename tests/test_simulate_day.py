"""The simulator's growing day (``simulate(..., day_s=...)``, issue 19's line by line): the pass
with one more line keeps every sample of the lines before, the navigation biases are the
default's, and the noise is the model's (the same spread as the default's draws)."""

import dataclasses

import numpy as np
import pytest

from arraycal.arrays import line_pass
from arraycal.scenario import load_scenario, pass_plan
from arraycal.simulate import simulate

from .conftest import ROOT

LINES = [
    ((-70.0, -60.0), (-70.0, 60.0)),
    ((-45.0, 60.0), (-45.0, -60.0)),
    ((0.0, -60.0), (60.0, 40.0)),
]


def day(lines, *, day_s=1200.0, seed=5, noise_seed=1):
    s = load_scenario(ROOT / "scenarios" / "array24.toml")
    s = dataclasses.replace(s, passes=[pass_plan(line_pass("pass1", lines, 2.0))])
    passes, truth, _ = simulate(s, None, seed, noise_seed, day_s=day_s)
    return passes[0], truth


def test_a_line_appended_keeps_the_samples_before():
    short, t1 = day(LINES[:2])
    long, t2 = day(LINES)
    on = short.nav.current_A != 0
    n = short.nav.time_s.size
    np.testing.assert_array_equal(long.nav.time_s[:n], short.nav.time_s)
    # the shorter pass's last epoch is the next line's first (the coil on)
    np.testing.assert_array_equal(long.nav.current_A[: n - 1], short.nav.current_A[:-1])
    # the navigation while the coil is on (the trailing coil-off track is the boat's transit
    # to the next line, which the shorter pass cannot know)
    last_on = np.flatnonzero(on)[-1]
    np.testing.assert_array_equal(long.nav.pose[: last_on + 1], short.nav.pose[: last_on + 1])
    for sid, series in short.sensors.items():
        m = series.time_s.size
        np.testing.assert_array_equal(long.sensors[sid].time_s[:m], series.time_s)
        np.testing.assert_array_equal(long.sensors[sid].b_nT[:m], series.b_nT)
    m = short.monitor.time_s.size
    np.testing.assert_array_equal(long.monitor.b_nT[:m], short.monitor.b_nT)
    np.testing.assert_array_equal(t1.nav_bias_rad["pass1"], t2.nav_bias_rad["pass1"])
    assert long.sensors["A001"].time_s.size > short.sensors["A001"].time_s.size


def test_the_default_redraws_the_samples_before():
    # what the growing day is for: the default draws a pass at once
    s = load_scenario(ROOT / "scenarios" / "array24.toml")
    got = []
    for lines in (LINES[:2], LINES):
        t = dataclasses.replace(s, passes=[pass_plan(line_pass("pass1", lines, 2.0))])
        got.append(simulate(t, None, 5, 1)[0][0])
    m = got[0].sensors["A001"].b_nT.shape[0]
    assert not np.array_equal(got[1].sensors["A001"].b_nT[:m], got[0].sensors["A001"].b_nT)


def test_the_biases_are_the_default_passes_and_the_noise_its_spread():
    p, truth = day(LINES)
    s = load_scenario(ROOT / "scenarios" / "array24.toml")
    t = dataclasses.replace(s, passes=[pass_plan(line_pass("pass1", LINES, 2.0))])
    q, default_truth, _ = simulate(t, None, 5, 1)
    np.testing.assert_array_equal(truth.nav_bias_rad["pass1"], default_truth.nav_bias_rad["pass1"])
    # the same noise model: two independent draws about the same track (the speed jitter moves
    # a line's epochs along it, not up or in heading) differ by sqrt(2) times the configured
    # spread; a sensor's noise likewise, coil off and at the same fluctuation's spread
    a = p.nav.pose - q[0].nav.pose
    cfg = s.config(None)
    on = p.nav.current_A != 0
    assert np.std(a[on, 2]) == pytest.approx(np.sqrt(2) * cfg.nav.position_noise_m, rel=0.15)
    assert np.std(a[on, 3]) == pytest.approx(
        np.sqrt(2) * np.radians(cfg.nav.heading_noise_deg), rel=0.15
    )


def test_the_drift_runs_over_the_day_not_the_pass():
    # the monitor sees the fluctuation: the same draws over days of 600 s and 6000 s differ by
    # the drift alone, (end - start) (1/600 - 1/6000) per second from the pass's start, the end
    # value uniform in drift_end_nT and the start in drift_start_nT
    s = load_scenario(ROOT / "scenarios" / "array24.toml")
    p, _ = day(LINES[:1], day_s=600.0)
    q, _ = day(LINES[:1], day_s=6000.0)
    t = p.monitor.time_s - p.nav.time_s[0]
    diff = p.monitor.b_nT - q.monitor.b_nT
    rate, at0 = np.polyfit(t, diff, 1)
    np.testing.assert_allclose(diff, np.outer(t, rate) + at0, atol=1e-9)
    span = rate / (1 / 600 - 1 / 6000)  # end - start, nT
    lo = s.drift_end_nT[0] - s.drift_start_nT[1]
    hi = s.drift_end_nT[1] - s.drift_start_nT[0]
    assert np.all((span > lo) & (span < hi)) and np.all(np.abs(at0) < 0.05)


def test_refused_for_the_real_sea():
    s = load_scenario(ROOT / "scenarios" / "array24.toml")
    t = dataclasses.replace(
        s,
        passes=[pass_plan(line_pass("pass1", LINES[:1], 2.0))],
        sensor_drift=dataclasses.replace(s.sensor_drift, offset_rate_nT_per_h=1.0),
    )
    with pytest.raises(ValueError, match="day_s"):
        simulate(t, None, 5, 1, day_s=1200.0)
