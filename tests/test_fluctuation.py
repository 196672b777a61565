"""Backgrounds that drift, a monitor far away, no monitor (issue 13): twin experiments on the
24-sensor array (``scenarios/array24.toml``), each departure drawn by the simulator and solved
through ``solve_passes``, against the same survey in the paper's world; and the pieces
(``arraycal.backgrounds``) against closed forms."""

import dataclasses
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from arraycal import fluctuation
from arraycal.backgrounds import (
    Q_GRID,
    _chi2_3_point,
    _fit,
    _walk,
    likelihoods,
    piecewise,
    smooth,
    window_labels,
    window_value,
)
from arraycal.data import Layout, Series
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


def test_own_clocks_with_a_distant_monitor_keep_the_transfer_s_time(tmp_path, clean):
    """Every sensor on its own clock and a monitor 3 s early: the monitor's rate in each own
    clock's first-order term is taken at the monitor's lag and gain (at its own time every
    sensor misfit alike)."""
    sc = array24(
        tmp_path,
        '[monitor]\ngain = 1.1\nlag_s = 3.0\n[sensor_clocks]\nown = "all"\noffset_s = 0.4\n'
        "drift_ppm = 20.0\n",
    )
    sol, truth = run(sc)
    assert {s.status for s in sol.sensors} <= {"ok", "weak"}, [s.note for s in sol.sensors]
    err, nees, outside = errors(sol, truth)
    assert err < 1.5 * clean[0] and honest(nees, outside, clean), (err, clean, nees, outside)


def test_with_no_monitor_the_array_is_its_own(tmp_path, clean):
    sol, truth = run(array24(tmp_path), monitor=False)
    assert {p.fluctuation.source for p in sol.passes} == {"array"}
    err, nees, outside = errors(sol, truth)
    assert err < 1.5 * clean[0] and honest(nees, outside, clean), (err, clean, nees, outside)
    assert {s.status for s in sol.sensors} <= {"ok", "weak"}


def test_six_sensors_side_by_side_without_a_monitor_settle_honestly(tmp_path):
    """Six neighbours in one row: the array's fluctuation and the poses are a fixed point it
    approaches slowly (two rounds left it 3.6 times the monitored error, sigmas too small):
    rounds until the poses stop moving."""
    passes, truth, layout = simulate(array24(tmp_path), seed=SEED, noise_seed=1)
    ids = list(layout.ids)[:6]
    keep = [layout.ids.index(s) for s in ids]
    lay = Layout(ids, layout.pose[keep], layout.sigma_hz_m[keep])
    row = [dataclasses.replace(p, sensors={s: p.sensors[s] for s in ids}) for p in passes]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        monitored = errors(solve_passes(row, None, lay), truth)
        alone = solve_passes([dataclasses.replace(p, monitor=None) for p in row], None, lay)
    err, nees, outside = errors(alone, truth)
    assert {p.fluctuation.source for p in alone.passes} == {"array"}
    assert err < 2.0 * monitored[0], (err, monitored)
    assert honest(nees, outside, monitored), (nees, outside, monitored)


def test_a_clean_monitor_s_transfer_is_read_off_the_maps(tmp_path, monkeypatch):
    """With a monitor that agrees with its prior, the transfer comes from the sensors' maps of
    the monitor and their attitudes: no second look at every epoch (the 100-sensor solve's
    time), and the gain is still the truth's (1) within its sigma's reach."""
    with_poses = []
    real = fluctuation.estimate

    def spy(p, **kw):
        with_poses.append(kw.get("poses") is not None)
        return real(p, **kw)

    monkeypatch.setattr(fluctuation, "estimate", spy)
    sol, _ = run(array24(tmp_path))
    t = sol.passes[0].fluctuation.transfer
    assert not any(with_poses), with_poses
    assert t.matrix is not None and t.gain_determined
    reach = np.maximum(5 * t.gain_sigma, 0.005)
    assert np.all(np.abs(t.gain - 1.0) < reach), (t.gain, t.gain_sigma)


def test_with_walking_backgrounds_the_transfer_is_read_off_the_maps(tmp_path, monkeypatch, clean):
    """Backgrounds that walk and a distant monitor: the fluctuation goes through the transfer
    read off the maps (coil-off departures from the windows' means). Fitted to every epoch,
    the walk between the windows passed for fluctuation: on realism24 a gain 0.9 % off at 17
    sigma where the monitor was true."""
    sc = array24(
        tmp_path,
        "[sensor_drift]\noffset_rate_nT_per_h = 4.0\nrandom_walk_nT_per_sqrt_h = 1.0\n"
        "[monitor]\ngain = 1.1\nlag_s = 3.0\n",
    )
    applied = []
    real = fluctuation.through

    def spy(pf, transfer):
        applied.append(transfer)
        return real(pf, transfer)

    monkeypatch.setattr(fluctuation, "through", spy)
    sol, truth = run(sc)
    assert applied  # the monitor went through the maps' transfer
    for p in sol.passes:
        t = p.fluctuation.transfer
        assert p.fluctuation.source == "monitor"  # through the maps, not monitor+array
        # reported as the last poses see it: the one applied, within what would depart
        assert any(np.allclose(t.matrix, a.matrix, atol=0.01) for a in applied)
        assert np.allclose(t.gain, 1.1, rtol=0.01), (t.gain, t.gain_sigma)
        assert abs(t.lag_s - 3.0) < max(3 * t.lag_sigma_s, 0.01), (t.lag_s, t.lag_sigma_s)
    err, nees, outside = errors(sol, truth)
    assert err < 1.5 * clean[0] and honest(nees, outside, clean), (err, clean, nees, outside)


def test_a_monitor_counts_where_its_record_is_at_the_lagged_time():
    """Beyond its record's ends the interpolated monitor holds its first or last value: an
    epoch whose lagged time falls there (or in a gap) is not the monitor's."""
    t = np.arange(0.0, 20.0, 0.5)
    mon = Series(np.r_[np.arange(0.0, 5.0), np.arange(12.0, 16.0)], np.zeros((9, 3)))  # a gap
    p, g = SimpleNamespace(monitor=mon), SimpleNamespace(t=t, state=np.zeros(t.size, int))

    def seen(u):
        return (u >= 0.0) & (u <= 15.0) & ~((u > 4.0) & (u < 12.0))

    np.testing.assert_array_equal(fluctuation._monitor_ok(p, g, 3.0), seen(t - 3.0))
    np.testing.assert_array_equal(fluctuation._monitor_ok(p, g), seen(t))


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


def test_a_walk_is_seen_at_its_false_alarm_rate_and_a_real_one_always():
    rng = np.random.default_rng(5)
    t = np.linspace(0.0, 3600.0, 16)
    var = np.full(t.size, 1e-4)
    lines = [np.outer(t, rng.normal(size=3)) * 1e-3 + 1e-2 * rng.standard_normal((16, 3))]
    lines += [1e-2 * rng.standard_normal((16, 3)) for _ in range(1999)]
    seen = np.mean([_walk(likelihoods(t, v, var), 0.01) > 0 for v in lines])
    assert 0.003 < seen < 0.025, seen
    walks = [np.cumsum(0.05 * rng.standard_normal((16, 3)), axis=0) for _ in range(20)]
    assert all(_walk(likelihoods(t, w, var), 0.01 / 100) > 0 for w in walks)


def test_the_likelihoods_of_every_intensity_at_once_are_each_fit_s():
    rng = np.random.default_rng(2)
    t = np.sort(rng.uniform(0, 7200, 9))
    v, var = rng.normal(size=(9, 3)), rng.uniform(0.01, 1.0, 9)
    np.testing.assert_allclose(
        likelihoods(t, v, var), [_fit(t, v, var, q)[0] for q in Q_GRID], rtol=1e-12, atol=1e-9
    )
    assert abs(_chi2_3_point(0.01) - 11.3449) < 1e-3 and abs(_chi2_3_point(0.05) - 7.8147) < 1e-3


def test_through_a_transfer_turns_the_monitor_s_record_and_its_noise():
    """``through`` puts the monitor's record through a 3 x 3 transfer (monitor over array) in
    place of the prior's gain: the array's fluctuation back exactly, the noise through it."""
    rng = np.random.default_rng(2)
    d = rng.normal(size=(50, 3))  # the array's fluctuation
    m = np.array([[1.1, 0.02, 0.0], [0.0, 0.9, 0.01], [0.0, 0.0, -1.2]])  # one axis flipped
    prior = fluctuation.TransferPrior(gain=1.0, gain_sigma=0.5)
    pf = fluctuation.PassFluctuation(
        "p",
        "monitor",
        0.1,
        {},
        {},
        enu={"A": (d @ m.T) / prior.gain},  # the monitor's record over the prior gain
        transfer=fluctuation.Transfer(3.0, 0.01, prior),
    )
    t = fluctuation.Transfer(0.0, 0.0, prior, np.diag(m), np.full(3, 0.01), m)
    out = fluctuation.through(pf, t)
    np.testing.assert_allclose(out.enu["A"], d, atol=1e-12)
    a = np.linalg.inv(m)
    assert out.noise_nT == pytest.approx(0.1 * np.sqrt(np.mean(np.diag(a @ a.T))))
    assert (out.transfer.lag_s, out.transfer.lag_sigma_s) == (3.0, 0.01)  # the lag it was at
    assert out.transfer.matrix is m


def test_a_transfer_departs_from_the_one_applied_not_from_the_prior():
    """A distant monitor's gain once applied is not news in the next round (it ran every round
    against the prior); a misfit counts where the fluctuation came off the maps."""
    from arraycal.rounds import _transfer_departs

    prior = fluctuation.TransferPrior(gain=1.0, gain_sigma=0.5)
    p = SimpleNamespace(monitor=object(), noise=SimpleNamespace(monitor_nT=0.1))

    def fl(gain, misfit=0.05, maps=True):
        t = fluctuation.Transfer(0.0, 0.01, prior, np.full(3, gain), np.full(3, 0.002))
        t.misfit_nT = misfit
        return fluctuation.PassFluctuation(
            "p", "monitor", 0.1, {}, {}, transfer=t, maps={"A": np.eye(3)} if maps else {}
        )

    first = fl(np.nan)  # before any pose: the prior's gain applied
    assert _transfer_departs(fl(1.1), p, first)
    assert not _transfer_departs(fl(1.101), p, fl(1.1))
    assert not _transfer_departs(fl(1.001), p, first)
    assert _transfer_departs(fl(1.0, misfit=0.5), p, first)
    assert not _transfer_departs(fl(1.0, misfit=0.5), p, fl(1.0, misfit=0.5, maps=False))


def test_window_values_of_every_sensor_at_once_are_each_sensor_s():
    rng = np.random.default_rng(1)
    labels = np.full(400, -1)
    labels[10:50], labels[100:160], labels[300:305] = 0, 1, 2
    keep = rng.random((5, 400)) > 0.3
    keep[3, 300:305] = False  # a window the sensor has no epoch in
    v = rng.normal(size=(5, 400, 3))
    each = np.stack([window_value(labels, keep[k], v[k]) for k in range(5)])
    np.testing.assert_array_equal(window_value(labels, keep, v), each)


def test_the_monitor_s_lag_and_maps_come_from_the_coil_off_windows_alone(tmp_path):
    # they are fitted at those epochs alone (fluctuation._at_windows): readings scrambled while
    # the coil is on change neither, though the backgrounds and fluctuation are still given at
    # every sample
    sc = array24(tmp_path, "[monitor]\nlag_s = 2.0\n")
    passes, _, _ = simulate(sc, seed=SEED, noise_seed=1)
    p = passes[0]
    rng = np.random.default_rng(0)
    on = {s: np.interp(v.time_s, p.nav.time_s, p.nav.current_A) != 0 for s, v in p.sensors.items()}
    scrambled = dataclasses.replace(
        p,
        sensors={
            s: Series(v.time_s, v.b_nT + on[s][:, None] * rng.normal(0, 500, v.b_nT.shape))
            for s, v in p.sensors.items()
        },
    )
    a, b = fluctuation.estimate(p), fluctuation.estimate(scrambled)
    assert abs(a.transfer.lag_s - 2.0) < 3 * a.transfer.lag_sigma_s
    assert a.transfer.lag_s == pytest.approx(b.transfer.lag_s, abs=1e-9)
    assert a.transfer.lag_sigma_s == pytest.approx(b.transfer.lag_sigma_s, rel=1e-6)
    for s in a.maps:
        assert np.allclose(a.maps[s], b.maps[s], atol=1e-9)
        assert a.background[s].shape == p.sensors[s].b_nT.shape


def test_observations_on_one_time_base_share_arrays_and_equal_those_prepared_alone(tmp_path):
    # prepare makes one array of the times, ampere-turns and the monitor's geographic record
    # for all the sensors of a time base (400 sensors: 1.3 GB as copies); the backgrounds are
    # made from their knots when asked for: the same observations as one sensor at a time
    from arraycal.prepare import prepare

    passes, _, _ = simulate(array24(tmp_path), seed=SEED, noise_seed=1)
    p = passes[0]
    fl = {p.name: fluctuation.estimate(p)}
    assert isinstance(fl[p.name].background, fluctuation.Backgrounds)
    obs = prepare([p], fluctuations=fl)
    assert len(obs) > 2
    for o in obs[1:]:
        for name in ("time_s", "ampere_turns", "dmon_nT", "coil_pose"):
            assert getattr(o, name) is getattr(obs[0], name)
    alone = prepare([p], [obs[5].sensor_id], fluctuations=fl)[0]
    for name in ("time_s", "ampere_turns", "dmon_nT", "coil_pose", "b_nT", "background_nT"):
        assert np.array_equal(getattr(alone, name), getattr(obs[5], name))


def test_the_lag_s_coarse_costs_are_the_cross_correlation_of_every_lag():
    # lag._coarse: -sum_k tr(B_k(L) A_k^-1 B_k(L)^T), B_k(L) = sum_c x_k(c) m(t_c - L)^T over
    # the coil-off epochs, m zero outside the pass: against a loop over lags and epochs
    from arraycal.lag import _coarse, monitor_ref
    from arraycal.noise import TransferPrior

    rng = np.random.default_rng(5)
    t = np.arange(300) * 0.2
    windows = np.full(t.size, -1)
    windows[:40], windows[130:170], windows[260:] = 0, 1, 2
    g = SimpleNamespace(t=t, windows=windows)
    ok = rng.random(t.size) > 0.1
    p = SimpleNamespace(monitor=SimpleNamespace(time_s=t - 1.0, b_nT=rng.normal(size=(300, 3))))
    cols = np.flatnonzero(windows >= 0)
    x = rng.normal(size=(4, cols.size, 3))
    a = rng.normal(size=(4, 3, 5))
    a = a @ a.swapaxes(1, 2)
    prior = TransferPrior(lag_s=0.0, lag_sigma_s=10.0)
    m = monitor_ref(p, g, ok, 0.0)
    m = np.nan_to_num(m - window_value(windows, ok, m)) * ok[:, None]
    lags = np.arange(-45, 46) * 0.2  # reaching beyond the pass's ends (300 epochs: 60 s)
    want = []
    for n in range(-45, 46):
        b = np.zeros((4, 3, 3))
        for c, tc in enumerate(cols):
            if 0 <= tc - n < t.size:
                b += x[:, c, :, None] * m[tc - n][None, None, :]
        want.append(-sum(np.trace(bk @ np.linalg.inv(ak) @ bk.T) for bk, ak in zip(b, a)))
    got = _coarse(p, g, ok, x, cols=cols, a=a, prior=prior)(lags)
    np.testing.assert_allclose(got - (lags / 10.0) ** 2, want, rtol=1e-6)  # A regularised 1e-9


def test_the_first_noise_at_the_windows_epochs_alone_is_the_whole_pass_s():
    # fluctuation.estimate takes it from the windows' epochs alone (passgrid.at_windows):
    # differences only between epochs that follow one another, as on the whole pass; without
    # ``adjacent`` the jumps between windows (a drifting background) would count
    from arraycal.backgrounds import first_noise

    rng = np.random.default_rng(2)
    t = np.arange(500.0)
    windows = window_labels((t % 100) < 30)
    u = rng.normal(size=(3, 500, 3)) + 50.0 * (t // 100)[None, :, None]  # steps between
    use = (windows >= 0)[None, :] & (rng.random((3, 500)) > 0.2)
    cols = np.flatnonzero(windows >= 0)
    whole = first_noise(u, use)
    np.testing.assert_array_equal(first_noise(u[:, cols], use[:, cols], np.diff(cols) == 1), whole)
    assert np.all(first_noise(u[:, cols], use[:, cols]) > whole)
