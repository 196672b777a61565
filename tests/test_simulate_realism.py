"""The simulator's real sea (``arraycal.realism``; issues 13 and 14): each scenario key does what
it says, checked against the clean simulation of the same seed (the departures draw from
streams of their own, so everything else is the same draw) and against truth.json; at their
defaults nothing changes."""

import dataclasses
import json
import warnings

import numpy as np
import pytest

from arraycal.api import simulate_to_dir, solve_dirs, solve_passes
from arraycal.errors import InputError
from arraycal.frames import pose_m_deg, world2body_matrix
from arraycal.io.passdir import read_pass
from arraycal.realism import SensorClocks
from arraycal.scenario import load_scenario
from arraycal.simulate import simulate

from .conftest import ROOT, noise_free, scenario

pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")

OFF = [(1.0, 49.0), (101.0, 149.0)]  # the paper pass's coil-off periods (s), edges left out
DT = 0.2  # the paper's 5 Hz


def with_keys(**tables):
    """The paper's scenario with these tables updated (``monitor``, ``sensor_drift``, ...)."""

    def modify(d):
        for name, table in tables.items():
            if name == "base":
                table(d)
            else:
                d.setdefault(name, {}).update(table)

    return scenario(modify)


def two_days(d):
    legs = d["passes"][0]["legs"]
    d["passes"] = [
        {"name": "day1", "start_time_s": 0.0, "legs": legs},
        {"name": "day2", "start_time_s": 86400.0, "legs": legs},
    ]


def coil_off(t, start=0.0):
    return np.any([(t > start + a) & (t < start + b) for a, b in OFF], axis=0)


def test_defaults_leave_the_simulation_as_without_the_keys():
    def strip(d):
        for table in ("sensor_drift", "sensor_clocks"):
            d.pop(table, None)
        for key in ("gain", "lag_s", "interval_s", "stamp"):
            d["monitor"].pop(key, None)

    bare, keyed = scenario(strip), scenario()
    assert keyed.sensor_drift.offset is False and keyed.monitor_transfer.identity
    for sc in (bare, keyed):
        assert not sc.sensor_clocks.own
    (a,), ta, _ = simulate(bare, "L-L(5)", seed=7)
    (b,), tb, _ = simulate(keyed, "L-L(5)", seed=7)
    assert ta.sea == tb.sea == {}
    np.testing.assert_array_equal(a.sensors["S1"].b_nT, b.sensors["S1"].b_nT)
    np.testing.assert_array_equal(a.sensors["S1"].time_s, b.sensors["S1"].time_s)
    np.testing.assert_array_equal(a.monitor.b_nT, b.monitor.b_nT)
    np.testing.assert_array_equal(a.nav.pose, b.nav.pose)


def test_offset_drift_is_the_drawn_rate_in_the_coil_off_readings():
    rate = 20.0
    (clean,), _, _ = simulate(scenario(), "L-L(5)", seed=3)
    sc = with_keys(sensor_drift={"offset_rate_nT_per_h": rate})
    (p,), truth, _ = simulate(sc, "L-L(5)", seed=3)
    np.testing.assert_array_equal(p.nav.pose, clean.nav.pose)  # the same draws elsewhere
    np.testing.assert_array_equal(p.monitor.b_nT, clean.monitor.b_nT)
    t = p.sensors["S1"].time_s
    off = coil_off(t)
    diff = p.sensors["S1"].b_nT - clean.sensors["S1"].b_nT
    drawn = np.asarray(truth.sea["offset_drift"]["passes"]["pass1"]["S1"]["rate_nT_per_h"])
    assert np.all(np.abs(drawn) > 0.5) and np.all(np.abs(drawn) < 5 * rate)
    for axis in range(3):
        slope, _ = np.polyfit(t[off] / 3600.0, diff[off, axis], 1)
        assert slope == pytest.approx(drawn[axis], rel=1e-9)
    np.testing.assert_allclose(diff[0], 0.0, atol=1e-9)  # from 0 at the pass's first sample


def test_the_random_walk_has_its_intensity_and_truth_its_end():
    q = 30.0  # nT/sqrt(h)
    (clean,), _, _ = simulate(scenario(), "L-L(5)", seed=5)
    (p,), truth, _ = simulate(
        with_keys(sensor_drift={"random_walk_nT_per_sqrt_h": q}), "L-L(5)", seed=5
    )
    walk = p.sensors["S1"].b_nT - clean.sensors["S1"].b_nT
    steps = np.diff(walk, axis=0)
    # each step N(0, q^2 dt / 1 h): 1000 steps per axis give its variance to about 5 %
    assert np.var(steps) == pytest.approx(q**2 * DT / 3600.0, rel=0.1)
    doc = truth.sea["offset_drift"]["passes"]["pass1"]["S1"]
    np.testing.assert_allclose(doc["random_walk_end_nT"], walk[-1], atol=1e-9)
    np.testing.assert_allclose(doc["rate_nT_per_h"], 0.0)
    np.testing.assert_allclose(
        doc["largest_departure_nT"], np.abs(walk - walk.mean(axis=0)).max(axis=0), atol=1e-9
    )


def test_tilt_creep_turns_the_main_field_into_the_reading_change():
    """Noise-free and without a fluctuation, a coil-off reading is the main field in the sensor's
    axes at its attitude of that instant: truth.json's start and end poses, in between linear."""
    sc = with_keys(base=noise_free, sensor_drift={"tilt_creep_deg_per_h": 36.0})
    (p,), truth, _ = simulate(sc, "L-L(5)", seed=2)
    doc = truth.sea["tilt_creep"]["passes"]["pass1"]["S1"]
    t = p.sensors["S1"].time_s
    start, end = np.array(doc["pose_at_start_m_deg"]), np.array(doc["pose_at_end_m_deg"])
    assert doc["mid_time_s"] == 100.0
    np.testing.assert_allclose((start + end) / 2, pose_m_deg(truth.pose[0]))
    rates = np.array([doc["pitch_deg_per_h"], doc["roll_deg_per_h"]])
    np.testing.assert_allclose(end[4:] - start[4:], rates * 200.0 / 3600.0)
    assert np.all(np.abs(end[4:] - start[4:]) > 0.05)  # 2 deg 1-sigma in the 200 s pass
    off = coil_off(t)
    att = start[3:] + (t[off, None] / 200.0) * (end[3:] - start[3:])
    expect = world2body_matrix(*np.radians(att).T) @ sc.stable_enu_nT
    np.testing.assert_allclose(p.sensors["S1"].b_nT[off], expect, atol=1e-6)
    # the stable field's reading changed by main_field_change_nT between the pass's ends
    ends = world2body_matrix(*np.radians([start[3:], end[3:]]).T) @ sc.stable_enu_nT
    np.testing.assert_allclose(doc["main_field_change_nT"], ends[1] - ends[0], atol=1e-9)
    # a rotation keeps the field's size
    np.testing.assert_allclose(np.linalg.norm(expect, axis=1), np.linalg.norm(sc.stable_enu_nT))


def _detrended(t, b):
    """``b`` (N, 3) less a straight line in each coil-off period; NaN elsewhere."""
    out = np.full_like(b, np.nan)
    for a, c in OFF:
        sel = (t > a) & (t < c)
        for ax in range(3):
            out[sel, ax] = b[sel, ax] - np.polyval(np.polyfit(t[sel], b[sel, ax], 1), t[sel])
    return out


def _pairs(p, enu, shift_s):
    """The sensor's ENU readings and the monitor's samples at ``shift_s`` earlier than each
    reading's true time (its stamp less the sensor's lag), in the coil-off periods."""
    tc = p.sensors["S1"].time_s - p.sensor_lag_s
    tm = p.monitor.time_s
    i = np.round((tc - shift_s - tm[0]) / DT).astype(int)
    ok = (i >= 0) & (i < len(tm)) & coil_off(tc) & coil_off(tm[np.clip(i, 0, len(tm) - 1)])
    return enu[ok], p.monitor.b_nT[i[ok]], tc[ok], tm[i[ok]]


def _lag_by_cross_correlation(p, enu, max_shift=40):
    """The monitor's lead (s) over the sensor: the shift of the monitor's record that best
    matches the sensor's coil-off readings turned into ENU, each detrended per period."""
    s = _detrended(p.sensors["S1"].time_s - p.sensor_lag_s, enu)
    m = _detrended(p.monitor.time_s, p.monitor.b_nT)
    tc, tm = p.sensors["S1"].time_s - p.sensor_lag_s, p.monitor.time_s
    score = {}
    for k in range(-max_shift, max_shift + 1):
        i = np.round((tc - k * DT - tm[0]) / DT).astype(int)
        ok = (i >= 0) & (i < len(tm)) & np.isfinite(s[:, 0])
        ok[ok] &= np.isfinite(m[i[ok], 0])
        x, y = s[ok], m[i[ok]]
        score[k] = np.mean([np.corrcoef(x[:, a], y[:, a])[0, 1] ** 2 for a in range(3)])
    return max(score, key=score.get) * DT, score


def _enu(p, pose):
    """A sensor's readings (N, 3) turned into ENU by its true attitude: C^T b."""
    return p.sensors["S1"].b_nT @ world2body_matrix(*pose[3:])


@pytest.mark.parametrize("lag", [0.0, 3.0, -1.4])
def test_the_monitors_lag_is_recovered_by_cross_correlation(lag):
    sc = with_keys(monitor={"lag_s": lag})
    (p,), truth, _ = simulate(sc, "H-H(5)", seed=1)
    found, score = _lag_by_cross_correlation(p, _enu(p, truth.pose[0]))
    assert found == pytest.approx(lag, abs=1e-9)
    assert score[round(lag / DT)] > 0.9 and sorted(score.values())[-2] < 0.1
    if lag:
        assert truth.sea["monitor"]["lag_s"] == lag and truth.sea["monitor"]["present"]


def test_the_monitors_gain_scales_what_it_sees():
    gain = [1.1, 0.9, 1.2]
    (p,), truth, _ = simulate(with_keys(monitor={"gain": gain}), "H-H(5)", seed=1)
    (clean,), _, _ = simulate(scenario(), "H-H(5)", seed=1)
    np.testing.assert_array_equal(p.monitor.time_s, clean.monitor.time_s)
    x, y, tx, ty = _pairs(p, _enu(p, truth.pose[0]), 0.0)
    np.testing.assert_allclose(tx, ty, atol=1e-9)
    assert len(x) > 400
    for a in range(3):
        assert np.polyfit(x[:, a], y[:, a], 1)[0] == pytest.approx(gain[a], rel=0.01)
    np.testing.assert_allclose(truth.sea["monitor"]["gain"], np.diag(gain))
    three = with_keys(monitor={"gain": [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]})
    assert three.monitor_transfer.gain[0] == (1.0, 0.1, 0.0)


@pytest.mark.parametrize(
    ("interval", "stamp", "window"),
    [
        (0.4, "start", (0.0, 0.4)),
        (0.4, "centre", (-0.2, 0.2)),
        (0.4, "end", (-0.4, 0.0)),
        (60.0, "centre", (-30.0, 30.0)),
        (1.0, "start", (0.0, 1.0)),
    ],
)
def test_interval_means_are_stamped_by_their_convention(interval, stamp, window):
    """Each value is the mean of the instantaneous record over its window (noise off)."""
    quiet = {"noise_nT": 0.0}
    (clean,), _, _ = simulate(with_keys(monitor=quiet), "H-H(5)", seed=4)
    sc = with_keys(monitor={**quiet, "interval_s": interval, "stamp": stamp})
    (p,), truth, _ = simulate(sc, "H-H(5)", seed=4)
    assert truth.sea["monitor"]["interval_s"] == interval
    t = p.monitor.time_s
    np.testing.assert_allclose(t / interval, np.round(t / interval), atol=1e-9)
    assert t[0] < 0.0 + 1e-9 and t[-1] > 200.0 - 1e-9  # the pass covered
    tc, bc = clean.monitor.time_s, clean.monitor.b_nT
    inside = (t + window[0] >= tc[0] - DT / 2) & (t + window[1] <= 200.0)
    assert inside.sum() >= 200.0 / interval - 2
    for tk, bk in zip(t[inside], p.monitor.b_nT[inside]):
        sel = (tc > tk + window[0]) & (tc < tk + window[1])
        np.testing.assert_allclose(bk, bc[sel].mean(axis=0), atol=1e-9)


def test_a_lagged_interval_mean_is_the_plain_one_later():
    quiet = {"noise_nT": 0.0, "interval_s": 1.0, "stamp": "start"}
    (a,), _, _ = simulate(with_keys(monitor=quiet), "H-H(5)", seed=4)
    (b,), _, _ = simulate(with_keys(monitor={**quiet, "lag_s": 3.0}), "H-H(5)", seed=4)
    ka = {round(t): v for t, v in zip(a.monitor.time_s, a.monitor.b_nT)}
    for t, v in zip(b.monitor.time_s, b.monitor.b_nT):
        if 0 <= t and t + 3 + 1 <= 200:
            np.testing.assert_allclose(v, ka[round(t) + 3], atol=1e-9)


def test_no_monitor_writes_no_monitor_file_and_solves(tmp_path):
    path = tmp_path / "nomon.toml"
    path.write_text(
        'format = "arraycal-scenario/1"\n'
        f'base = "{ROOT / "scenarios" / "paper.toml"}"\n'
        "[monitor]\npresent = false\n"
    )
    (d,) = simulate_to_dir(path, tmp_path / "sim", config="H-H(5)", seed=1)
    assert not (d / "monitor.csv").exists() and (d / "sensors.csv").is_file()
    assert read_pass(d).monitor is None
    truth = json.loads((tmp_path / "sim" / "truth.json").read_text())
    assert truth["monitor"]["present"] is False
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = solve_dirs([d], tmp_path / "sol", tmp_path / "sim" / "layout.csv", figures=False)
    assert (tmp_path / "sol" / "solution.json").is_file() and len(sol.sensors) == 1


def test_own_clocks_stamp_with_their_offset_and_drift_across_days():
    def days(d):
        two_days(d)
        d["sampling"]["clock_offset_s"] = 0.05

    (c1, c2), _, _ = simulate(scenario(days), "L-L(5)", seed=6)
    sc = with_keys(base=days, sensor_clocks={"given": {"S1": [0.4, 20.0]}, "offset_s": 9.0})
    assert sc.sensor_clocks.own == ("S1",)
    (p1, p2), truth, layout = simulate(sc, "L-L(5)", seed=6)
    assert layout.clock == ["S1"]  # the layout says which sensor keeps its own clock
    doc = truth.sea["clocks"]
    assert doc["reference_time_s"] == 0.0 and doc["sensors"]["S1"]["given"]
    for clean, p in ((c1, p1), (c2, p2)):
        true_t = clean.sensors["S1"].time_s - 0.05  # the shared clock's offset taken off
        stamp = p.sensors["S1"].time_s
        # navigation time = stamp + offset + drift (stamp - reference): 0.4 s late, 20 ppm slow
        np.testing.assert_allclose(stamp + 0.4 + 20e-6 * stamp, true_t, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(p.sensors["S1"].b_nT, clean.sensors["S1"].b_nT)
    late = (c2.sensors["S1"].time_s[0] - 0.05) - p2.sensors["S1"].time_s[0]
    assert late == pytest.approx(0.4 + 20e-6 * 86400.0, abs=1e-4)  # 2.13 s late a day later
    np.testing.assert_allclose(doc["sensors"]["S1"]["late_at_pass_s"]["day2"][0], late)
    np.testing.assert_allclose(doc["sensors"]["S1"]["late_at_pass_s"]["day1"][0], 0.4, atol=1e-5)


def test_drawn_clocks_have_their_sigmas_and_leave_shared_sensors_alone():
    path = ROOT / "scenarios" / "array24.toml"
    sc = load_scenario(path)
    ids = sc.sensor_ids
    own = ids[::2]
    sc = dataclasses.replace(
        sc,
        sensor_clocks=SensorClocks(
            own=tuple(own), offset_s=0.4, drift_ppm=20.0, distribution="sign"
        ),
    )
    short = dataclasses.replace(
        sc, passes=[dataclasses.replace(sc.passes[0], legs=sc.passes[0].legs[:3])]
    )
    (p,), truth, _ = simulate(short, "L-L(5)", seed=2)
    clocks = truth.sea["clocks"]["sensors"]
    assert sorted(clocks) == sorted(own)
    assert {abs(c["offset_s"]) for c in clocks.values()} == {0.4}
    assert {abs(c["drift_ppm"]) for c in clocks.values()} == {20.0}
    assert len({c["offset_s"] for c in clocks.values()}) == 2  # both signs drawn
    t0 = p.sensors[ids[1]].time_s
    for sid in ids:
        if sid not in own:
            np.testing.assert_array_equal(p.sensors[sid].time_s, t0)
        else:
            off, ppm = clocks[sid]["offset_s"], clocks[sid]["drift_ppm"]
            stamp = p.sensors[sid].time_s
            np.testing.assert_allclose(stamp + off + ppm * 1e-6 * stamp, t0, rtol=0, atol=1e-9)


def test_truth_json_carries_every_draw(tmp_path):
    path = tmp_path / "sea.toml"
    path.write_text(
        'format = "arraycal-scenario/1"\n'
        f'base = "{ROOT / "scenarios" / "paper.toml"}"\n'
        "[sensor_drift]\noffset_rate_nT_per_h = 2.0\nrandom_walk_nT_per_sqrt_h = 1.0\n"
        "tilt_creep_deg_per_h = 0.04\n"
        '[monitor]\ngain = 1.1\nlag_s = 3.0\ninterval_s = 1.0\nstamp = "start"\n'
        '[sensor_clocks]\nown = "all"\noffset_s = 0.4\ndrift_ppm = 20.0\n'
    )
    simulate_to_dir(path, tmp_path / "sim", seed=8)
    doc = json.loads((tmp_path / "sim" / "truth.json").read_text())
    _, truth, _ = simulate(load_scenario(path), None, seed=8)
    drift = doc["offset_drift"]["passes"]["pass1"]["S1"]
    assert set(drift) == {
        "rate_nT_per_h",
        "random_walk_end_nT",
        "offset_end_nT",
        "largest_departure_nT",
    }
    creep = doc["tilt_creep"]["passes"]["pass1"]["S1"]
    assert {"pitch_deg_per_h", "roll_deg_per_h", "pose_at_start_m_deg", "pose_at_end_m_deg"} <= set(
        creep
    )
    assert doc["monitor"]["gain"] == [[1.1, 0.0, 0.0], [0.0, 1.1, 0.0], [0.0, 0.0, 1.1]]
    assert doc["monitor"]["lag_s"] == 3.0 and doc["monitor"]["stamp"] == "start"
    assert set(doc["clocks"]["sensors"]["S1"]) == {
        "offset_s",
        "drift_ppm",
        "given",
        "late_at_pass_s",
    }
    assert "mid_time_s" in doc["tilt_creep"]["model"] or "mid-time" in doc["tilt_creep"]["model"]
    # the file is what the simulation drew
    np.testing.assert_allclose(
        drift["rate_nT_per_h"], truth.sea["offset_drift"]["passes"]["pass1"]["S1"]["rate_nT_per_h"]
    )
    assert doc["clocks"]["sensors"]["S1"]["offset_s"] == pytest.approx(
        truth.sea["clocks"]["sensors"]["S1"]["offset_s"]
    )


@pytest.mark.parametrize(
    ("tables", "message"),
    [
        ({"sensor_drift": {"rate_nT_per_h": 1.0}}, "unknown key"),
        ({"sensor_drift": {"tilt_creep_deg_per_h": -1.0}}, "at least 0"),
        ({"monitor": {"gain": [1.0, 2.0]}}, "monitor.gain"),
        ({"monitor": {"gain": "big"}}, "monitor.gain"),
        ({"monitor": {"stamp": "middle"}}, "monitor.stamp"),
        ({"monitor": {"interval_s": -1.0}}, "monitor.interval_s"),
        ({"sensor_clocks": {"own": ["S9"]}}, "S9"),
        ({"sensor_clocks": {"own": "some"}}, "sensor_clocks.own"),
        ({"sensor_clocks": {"given": {"S1": [0.4]}}}, "offset_s, drift_ppm"),
        ({"sensor_clocks": {"offset": 0.4}}, "unknown key"),
        ({"sensor_clocks": {"drift_ppm": -3.0}}, "at least 0"),
    ],
)
def test_bad_keys_are_refused_by_name(tables, message):
    with pytest.raises(InputError, match=message):
        with_keys(**tables)


def test_realism24_is_the_issues_survey():
    sc = load_scenario(ROOT / "scenarios" / "realism24.toml")
    assert len(sc.sensor_ids) == 24 and sc.default_config == "L-L(5)"
    depth = -sc.sensor_pose[:, 2]
    assert depth.min() >= 20.0 and depth.max() <= 40.0
    (day1, day2) = sc.passes
    assert day2.start_time_s - day1.start_time_s == 86400.0
    bearings = [{round(leg.bearing_deg) % 180 for leg in p.legs if leg.coil_on} for p in sc.passes]
    assert bearings == [{0}, {90}]  # north-south, then east-west: 90 deg apart
    for p, axis in ((day1, 0), (day2, 1)):
        across = sorted(leg.start_m[axis] for leg in p.legs if leg.coil_on)
        np.testing.assert_allclose(np.diff(across), 40.0)  # lawnmowers 40 m apart


def test_realism24_clean_is_solved_to_centimetres():
    """The twin experiment every case of benchmarks/realism.py starts from."""
    sc = load_scenario(ROOT / "scenarios" / "realism24.toml")
    passes, truth, layout = simulate(sc, None, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sol = solve_passes(passes, None, layout)
    err = [np.linalg.norm(s.pose[:3] - truth.pose[k][:3]) for k, s in enumerate(sol.sensors)]
    assert [s.sensor_id for s in sol.sensors] == truth.ids
    assert np.mean(err) < 0.05 and max(err) < 0.2
