"""Sensors on clocks of their own (issue 14, item 1), as twin experiments on the 24-sensor array:
the simulated passes with one sensor's time stamps shifted and stretched as an autonomous
logger's clock would stamp them (0.4 s late, drifting 20 ppm), solved with and without the
layout saying so; a clock group; lines over a sensor in one direction only; the layout's
``clock`` column; the planner's prediction."""

import json
import warnings
from dataclasses import replace

import numpy as np
import pytest
from scipy.stats import chi2

from arraycal.api import solve_passes
from arraycal.data import Layout, Series
from arraycal.errors import InputError
from arraycal.fisher import line_information, predict
from arraycal.io.passdir import read_layout, write_layout
from arraycal.io.solution import write_solution
from arraycal.prepare import prepare
from arraycal.scenario import load_scenario
from arraycal.settings import GRADES, SolveSettings, Survey
from arraycal.simulate import simulate

from .conftest import ROOT

SID = "A009"
OFFSET_S, DRIFT = 0.4, 20e-6
NEES_3SIGMA = chi2.ppf(0.9973, 6)  # a 6-D pose error outside "3 sigma"


def array24(modify_leg=None):
    sc = load_scenario(ROOT / "scenarios" / "array24.toml")
    if modify_leg is not None:
        sc = replace(
            sc,
            passes=[
                replace(p, legs=tuple(x for x in map(modify_leg, p.legs) if x is not None))
                for p in sc.passes
            ],
        )
    return sc


def on_own_clock(passes, sids, offset=OFFSET_S, drift=DRIFT):
    """The passes with the sensors ``sids`` logging on one clock of their own: a sample the
    simulator took at time T (the navigation's clock) is stamped T - offset - drift (T - T0),
    T0 the pass's first navigation epoch."""
    out = []
    for p in passes:
        t0 = p.nav.time_s[0]
        sensors = dict(p.sensors)
        for sid in sids:
            t = sensors[sid].time_s
            sensors[sid] = Series(t - offset - drift * (t - t0), sensors[sid].b_nT)
        out.append(replace(p, sensors=sensors))
    return out


def true_clock(p, offset=OFFSET_S, drift=DRIFT):
    """The clock of ``on_own_clock`` as the solver states it: navigation time less the
    lag-corrected stamp at the stamp t_ref (s), and the drift (ppm) of that difference."""
    t0 = p.nav.time_s[0]

    def at(t_ref):
        s = t_ref + p.sensor_lag_s
        return (s + offset - drift * t0) / (1 - drift) - s

    return at, 1e6 * drift / (1 - drift)


def declared(layout, clocks):
    """``layout`` with ``clocks`` ({sensor id: clock name}) in its clock column."""
    return replace(layout, clock=[clocks.get(sid) for sid in layout.ids])


def _solve(passes, layout):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return solve_passes(passes, SolveSettings(), layout)


def errors(sol, truth):
    """Per sensor id: (position error m, largest attitude error deg, NEES or None)."""
    out = {}
    for s in sol.sensors:
        e = s.pose - truth.pose[truth.ids.index(s.sensor_id)]
        e[3:] = np.angle(np.exp(1j * e[3:]))
        nees = float(e @ np.linalg.solve(s.cov, e)) if np.all(np.isfinite(s.cov)) else None
        out[s.sensor_id] = (
            float(np.linalg.norm(e[:3])),
            float(np.degrees(np.abs(e[3:])).max()),
            nees,
        )
    return out


def means(err):
    return np.mean([e[0] for e in err.values()]), np.mean([e[1] for e in err.values()])


@pytest.fixture(scope="module")
def twin():
    passes, truth, layout = simulate(array24(), None, seed=1)
    shared = _solve(passes, layout)
    own = on_own_clock(passes, [SID])
    return {
        "passes": passes,
        "truth": truth,
        "layout": layout,
        "shared": shared,
        "declared": _solve(own, declared(layout, {SID: SID})),
        "undeclared": _solve(own, layout),
    }


def test_a_declared_own_clock_is_recovered_with_the_poses(twin):
    sol, p = twin["declared"], twin["passes"][0]
    (c,) = sol.clocks
    assert (c.clock, c.pass_name, c.sensors) == (SID, p.name, (SID,))
    offset_at, drift_ppm = true_clock(p)
    assert c.offset.determined and c.offset.sigma < 0.01
    assert abs(c.offset.value - offset_at(c.reference_time_s)) < 3 * c.offset.sigma
    assert abs(c.drift.value - drift_ppm) < 3 * c.drift.sigma
    # the offset was applied by interpolating the navigation anew, not to first order
    assert c.offset.applied_by_reinterpolation == pytest.approx(c.offset.value, abs=0.01)
    # the pass's own offset stays, for the other 23 sensors, and is not pulled by this one
    tau = sol.passes[0].time_offset
    assert tau.estimated and abs(tau.value) < 3 * tau.sigma


def test_own_clock_costs_little_accuracy_and_the_covariance_stays_honest(twin):
    truth = twin["truth"]
    base, own = errors(twin["shared"], truth), errors(twin["declared"], truth)
    sensor = twin["declared"].by_id()[SID]
    assert sensor.status == "ok"
    # the clock's sensor and the array: within 1.5 times the shared-clock case
    assert sensor.sigma_position_m < 1.5 * twin["shared"].by_id()[SID].sigma_position_m
    assert own[SID][0] < 1.5 * base[SID][0] + 0.005
    for a, b in zip(means(own), means(base)):
        assert a < 1.5 * b
    # no sensor outside 3 sigma without a flag
    s = twin["declared"].by_id()
    outside = [k for k, (_, _, nees) in own.items() if nees is not None and nees > NEES_3SIGMA]
    assert all(s[k].status != "ok" for k in outside), outside
    assert np.mean([e[2] for e in own.values()]) < 12


def test_an_undeclared_own_clock_is_flagged(twin):
    sensor = twin["undeclared"].by_id()[SID]
    assert sensor.status != "ok" and "clock" in sensor.note
    assert not twin["undeclared"].clocks


def test_solution_json_reports_each_own_clock(twin, tmp_path):
    write_solution(twin["declared"], tmp_path, {})
    doc = json.loads((tmp_path / "solution.json").read_text())
    c = doc["clocks"][SID]
    assert c["sensors"] == [SID]
    (entry,) = c["passes"].values()
    for key, unit in (("offset_s", "s"), ("drift_ppm", "ppm")):
        q = entry[key]
        assert q["unit"] == unit and q["estimated"] and q["sigma"] > 0 and "determined" in q
    assert entry["offset_s"]["value"] == pytest.approx(0.41, abs=0.02)
    assert "applied_by_reinterpolation_s" in entry["offset_s"]
    assert isinstance(entry["reference_time_s"], float)
    write_solution(twin["shared"], tmp_path, {})
    assert json.loads((tmp_path / "solution.json").read_text())["clocks"] == {}


def test_a_clock_group_is_one_clock_for_its_sensors(twin):
    passes, truth, layout = twin["passes"], twin["truth"], twin["layout"]
    pair = ["A009", "A010"]
    sol = _solve(on_own_clock(passes, pair), declared(layout, dict.fromkeys(pair, "logger-1")))
    (c,) = sol.clocks
    assert c.clock == "logger-1" and c.sensors == tuple(pair)
    offset_at, _ = true_clock(passes[0])
    assert abs(c.offset.value - offset_at(c.reference_time_s)) < 3 * c.offset.sigma
    err = errors(sol, truth)
    for sid in pair:
        assert sol.by_id()[sid].status == "ok"
        assert err[sid][2] < NEES_3SIGMA


def one_way_smooth(leg):
    """North-south lines only, every one sailed north, with a smooth coil: no wobble, no
    speed jitter (with a quiet field, nothing but the along-track shift would tell a clock)."""
    if not leg.coil_on:
        return leg
    start, end = np.array(leg.start_m), np.array(leg.end_m)
    if abs(end[0] - start[0]) > 1.0:
        return None
    smooth = replace(
        leg,
        speed_jitter_mps=0.0,
        offset_sines=(),
        heading_sines=(),
        pitch_sines=(),
        roll_sines=(),
    )
    return replace(smooth, start_m=leg.end_m, end_m=leg.start_m) if end[1] < start[1] else smooth


@pytest.mark.parametrize("offset", [0.0, OFFSET_S])
def test_one_line_direction_cannot_separate_clock_and_position(offset):
    # a quiet day: no fluctuation from sample to sample, whose time signature against the
    # monitor's would tell the clock
    passes, truth, layout = simulate(replace(array24(one_way_smooth), random_nT=0.0), None, seed=1)
    # with the clock known (held at zero), the lines place the sensor
    known = [replace(p, noise=replace(p.noise, time_offset_s=0.0)) for p in passes]
    base = _solve(known, layout).by_id()[SID]
    assert base.status == "ok"
    sol = _solve(on_own_clock(passes, [SID], offset=offset), declared(layout, {SID: SID}))
    s = sol.by_id()[SID]
    assert s.status != "ok" and "not separated" in s.note
    assert s.sigma_position_m > 5 * base.sigma_position_m
    # along the lines (north) the position is the priors'; across them it is still known
    assert s.sigma[1] > 5 * s.sigma[0]
    # and the sigma is honest: the error along the lines (the clock's 0.8 m, where it is 0.4 s
    # late, for the most part) within 3 sigma
    error = s.pose - truth.pose[truth.ids.index(SID)]
    assert abs(error[1]) < 3 * s.sigma[1]


def test_prepare_applies_an_own_clock_to_its_sensor_alone():
    passes, _, _ = simulate(array24(), None, seed=1)
    p = passes[0]
    ref = 500.0
    plain = {o.sensor_id: o for o in prepare(passes)}
    clocked = {
        o.sensor_id: o for o in prepare(passes, sensor_clocks={(p.name, SID): (0.4, 2e-5, ref)})
    }
    t = p.sensors[SID].time_s - p.sensor_lag_s
    moved = t + 0.4 + 2e-5 * (t - ref)
    assert np.all(np.isin(clocked[SID].time_s, moved))
    np.testing.assert_array_equal(clocked["A001"].time_s, plain["A001"].time_s)
    np.testing.assert_array_equal(clocked["A001"].coil_rate, plain["A001"].coil_rate)


def test_the_planner_predicts_what_one_direction_leaves_of_an_own_clock():
    pose = np.array([[0.0, 0.0, -30.0, 0.5, 0.0, 0.0], [20.0, 5.0, -25.0, 1.0, 0.0, 0.0]])
    lay = Layout(["S1", "S2"], pose, np.tile([5.0, 3.0], (2, 1)))
    own = declared(lay, {"S1": "S1"})
    north = [((x, -80.0), (x, 80.0)) for x in (-10.0, 0.0, 10.0, 20.0, 30.0)]
    both = [ln if k % 2 == 0 else ln[::-1] for k, ln in enumerate(north)]
    # the navigation's clock known (S2's), S1's own clock not: one direction leaves S1's
    # position along the lines (north) to the priors, about 1 s x 2 m/s
    survey = Survey(noise=replace(GRADES["low"], time_offset_s=0.0))

    def sigma(lines, layout):
        return predict(line_information(lines, lay.ids, lay.pose, survey), layout).sigma

    known_one, own_one = sigma(north, lay), sigma(north, own)
    known_both, own_both = sigma(both, lay), sigma(both, own)
    assert own_one[0, 1] > 1.0 > 20 * known_one[0, 1]
    assert own_one[0, 0] < 1.2 * known_one[0, 0]  # across the lines: as with the clock known
    assert own_both[0, 1] < 1.5 * known_both[0, 1]  # both directions separate them
    np.testing.assert_allclose(own_one[1], known_one[1], rtol=1e-6)  # S2: the shared clock


LAYOUT = """sensor_id,x_m,y_m,z_m,clock
A,0,0,-30,shared
B,10,0,-30,own
C,20,0,-30,
D,30,0,-30,logger-1
E,40,0,-30,logger-1
F,50,0,-30,OWN
"""


def test_layout_clock_column(tmp_path):
    path = tmp_path / "layout.csv"
    path.write_text(LAYOUT)
    lay = read_layout(path)
    assert lay.clock == [None, "B", None, "logger-1", "logger-1", "F"]
    write_layout(lay, tmp_path / "again.csv")
    again = read_layout(tmp_path / "again.csv")
    assert again.clock == lay.clock
    plain = tmp_path / "plain.csv"
    plain.write_text("sensor_id,x_m,y_m,z_m\nA,0,0,-30\n")
    assert read_layout(plain).clock is None
    write_layout(read_layout(plain), tmp_path / "plain2.csv")
    assert "clock" not in (tmp_path / "plain2.csv").read_text()


def test_layout_clock_group_named_like_an_own_clock_is_refused(tmp_path):
    path = tmp_path / "layout.csv"
    path.write_text("sensor_id,x_m,y_m,z_m,clock\nA,0,0,-30,own\nB,10,0,-30,A\n")
    with pytest.raises(InputError) as err:
        read_layout(path)
    assert "line 3" in str(err.value) and "column 'clock'" in str(err.value)
    assert str(path) in str(err.value)


def test_a_knocked_sensor_on_its_own_clock_is_moved():
    """The movement test with an own clock (marginalised per pass with the sensor's other
    nuisances): the paper's sensor surveyed twice, knocked 0.3 m before the second day."""
    from .test_moved import two_passes

    passes, _, layout = simulate(two_passes({"dx_m": 0.3}), "L-L(5)", seed=4)
    sol = _solve(passes, declared(layout, {"S1": "S1"}))
    (s,) = sol.sensors
    assert s.status == "moved" and s.movement.moved
    assert [(c.clock, c.sensors) for c in sol.clocks] == [("S1", ("S1",))] * 2
    assert [c.pass_name for c in sol.clocks] == ["day1", "day2"]
