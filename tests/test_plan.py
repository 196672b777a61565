"""The survey planners: geometry (area, keep-outs, transits), monotone information, follow-up
lines close to the sensors they serve, determinism, exports, and the plan command."""

import json
import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from shapely import LineString, Point, Polygon

from arraycal.errors import InputError
from arraycal.fisher import line_information, predict
from arraycal.geodesy import Site, geodetic2enu
from arraycal.geometry import SurveyArea
from arraycal.io.planfile import geojson, gpx, read_plan_config
from arraycal.plan import followup_plan, initial_plan, lawnmower

from .conftest import ROOT, toml_value

SITE = ROOT / "scenarios" / "array24-site.toml"


@pytest.fixture(scope="module")
def layout():
    from arraycal.scenario import load_scenario
    from arraycal.simulate import nominal_layout

    return nominal_layout(load_scenario(ROOT / "scenarios" / "array24.toml"), None, 3)


@pytest.fixture(scope="module")
def config():
    return read_plan_config(SITE)


@pytest.fixture(scope="module")
def first(layout, config):
    return initial_plan(layout, config.survey, config.area, settings=config.settings)


def _legs(plan):
    yield from (LineString([ln.start, ln.end]) for ln in plan.lines)
    yield from (LineString(w) for w in plan.transits)


def test_lines_and_transits_stay_in_the_area_and_out_of_keep_outs(first, config):
    area = config.area
    assert first.lines and len(first.transits) == len(first.lines) - 1
    for leg in _legs(first):
        assert area.boundary.buffer(1e-6).covers(leg)
        assert not leg.crosses(area.blocked) and not leg.within(area.blocked)
        assert leg.intersection(area.blocked).length < 1e-6


def test_transit_is_routed_around_a_keep_out():
    area = SurveyArea(
        [[-100, -100], [100, -100], [100, 100], [-100, 100]],
        [[[-10, -50], [10, -50], [10, 50], [-10, 50]]],
    )
    route = area.route((-50.0, 0.0), (50.0, 0.0))
    path = LineString(route)
    assert len(route) > 2 and path.intersection(area.blocked).length < 1e-6
    assert path.length < 2 * np.hypot(50, 50) + 30  # round one end, not far away


def test_clip_splits_a_line_at_a_keep_out():
    area = SurveyArea(None, [[[-10, -10], [10, -10], [10, 10], [-10, 10]]])
    pieces = area.clip(((-100.0, 0.0), (100.0, 0.0)))
    assert len(pieces) == 2
    assert pieces[0][0][0] < pieces[0][1][0] < pieces[1][0][0] < pieces[1][1][0]  # direction kept


def test_initial_plan_meets_the_target_or_says_why(first, layout, config):
    s = config.settings
    meets = first.prediction.meets(s.target)
    assert set(first.missing) == {sid for sid, m in zip(layout.ids, meets) if not m}
    assert set(first.notes) == set(first.missing)
    assert first.sailing_time_s <= s.budget_s


def test_planned_first_pass_beats_a_lawnmower_of_the_same_sailing_time(first, layout, config):
    """Plain north-south lawnmowers over the array (spacing 10-60 m): none that sails no longer
    than the plan (5 % allowed) leaves fewer sensors short of the target."""
    mowers = [
        lawnmower(
            layout,
            config.survey,
            config.area,
            spacing_m=spacing,
            heading_deg=0.0,
            settings=config.settings,
        )
        for spacing in np.arange(10.0, 60.0, 1.0)
    ]
    same = [m for m in mowers if m.sailing_time_s <= 1.05 * first.sailing_time_s]
    assert same
    assert len(first.missing) <= min(len(m.missing) for m in same)


def test_sigma_never_rises_as_lines_are_added(first, layout, config):
    info = line_information([ln.xy for ln in first.lines], layout.ids, layout.pose, config.survey)
    previous = None
    for n in range(1, len(info) + 1):
        sig = predict(info[:n], layout).sigma_position_m
        sig = np.where(np.isfinite(sig), sig, np.inf)
        if previous is not None:
            assert np.all(sig <= previous * (1 + 1e-9))
        previous = sig
    assert np.all(np.isfinite(previous))


def test_planner_is_deterministic(first, layout, config):
    again = initial_plan(layout, config.survey, config.area, settings=config.settings)
    assert [ln.xy for ln in again.lines] == [ln.xy for ln in first.lines]
    np.testing.assert_array_equal(again.prediction.cov, first.prediction.cov)


def _solved_from(plan, layout, shift_weak=()):
    """A solution dictionary as read from solution.json: the plan's predicted covariance, the
    layout's poses; sensors in ``shift_weak`` marked weak."""
    out = {}
    for k, sid in enumerate(layout.ids):
        status = "weak" if sid in shift_weak else "ok"
        out[sid] = (np.nan_to_num(layout.pose[k]), plan.prediction.cov[k], status)
    return out


def test_followup_lines_pass_close_over_the_sensors_they_serve(first, layout, config):
    budget_cut = dict(_solved_from(first, layout, shift_weak=("A001", "A012")))
    # a poor first pass: inflate two sensors' covariance well above the target
    for sid in ("A001", "A012"):
        pose, cov, _ = budget_cut[sid]
        budget_cut[sid] = (pose, cov * 25.0, "weak")
    plan = followup_plan(layout, budget_cut, config.survey, config.area, settings=config.settings)
    assert plan.lines
    served = set()
    depth = -layout.pose[:, 2]
    for ln in plan.lines:
        ids = ln.purpose.split()
        assert ids, "every follow-up line names the sensors it is for"
        for sid in ids:
            k = layout.ids.index(sid)
            d = LineString([ln.start, ln.end]).distance(Point(layout.pose[k, :2]))
            assert d <= config.settings.followup_reach_depths * depth[k] + 1e-6
            served.add(sid)
    assert {"A001", "A012"} <= served
    assert not plan.missing
    for leg in _legs(plan):
        assert leg.intersection(config.area.blocked).length < 1e-6
    before = plan.before.sigma_position_m
    after = plan.prediction.sigma_position_m
    assert np.all(after <= before * 1.001 + 1e-12)


def test_followup_ties_do_not_turn_on_the_last_digits(first, layout, config):
    """Lines that serve a close sensor (weak, inside the target: any line within reach will do)
    tie; which is taken must not turn on the last digits of the solved poses (another machine's
    arithmetic), nor on the first of several equal rates by index (``greedy._first_best``)."""
    from arraycal.greedy import _first_best

    assert _first_best(np.array([1.0, 3.0, 3.0 * (1 + 1e-15), 2.0])) == 1
    assert _first_best(np.array([-np.inf, -np.inf])) == 0
    weak = ("A001", "A006", "A012", "A019")
    solved = _solved_from(first, layout, shift_weak=weak)
    rng = np.random.default_rng(0)

    def lines(s):
        plan = followup_plan(layout, s, config.survey, config.area, settings=config.settings)
        return [np.round(ln.xy, 6).tolist() for ln in plan.lines]

    want = lines(solved)
    assert want
    for _ in range(3):  # (each of these nudges changed the plan before)
        nudged = {
            sid: (pose * (1 + 1e-13 * rng.choice([-1, 1], 6)), cov, status)
            for sid, (pose, cov, status) in solved.items()
        }
        assert lines(nudged) == want


def test_sensor_under_a_keep_out_is_reported(layout, config):
    k = layout.ids.index("A016")
    x, y = layout.pose[k, :2]
    blocked = SurveyArea(
        config.area.boundary.exterior.coords[:-1],
        [Polygon([(x - 60, y - 60), (x + 60, y - 60), (x + 60, y + 60), (x - 60, y + 60)])],
        ["shallows"],
    )
    plan = initial_plan(layout, config.survey, blocked, settings=config.settings)
    assert "A016" in plan.missing
    assert "shallows" in plan.notes["A016"]
    solved = _solved_from(plan, layout)
    fu = followup_plan(layout, solved, config.survey, blocked, settings=config.settings)
    assert "A016" in fu.missing and "keep-out" in fu.notes["A016"]


def test_a_sensor_outside_the_area_is_reported_not_a_crash(layout, config):
    # the top-up met a short sensor that no candidate line reaches: max() of no rates
    import dataclasses

    from arraycal.data import Layout

    _, _, east, north = config.area.boundary.bounds
    pose = np.vstack([layout.pose, [east + 30, north + 30, -25, np.nan, np.nan, np.nan]])
    out = Layout(layout.ids + ["X01"], pose, np.vstack([layout.sigma_hz_m, [[2.0, 3.0]]]))
    for budget in (None, config.settings.budget_s):
        loose = dataclasses.replace(config.settings, budget_s=budget)
        plan = initial_plan(out, config.survey, config.area, settings=loose)
        assert "X01" in plan.missing and "no line inside the area reaches it" in plan.notes["X01"]


@pytest.mark.parametrize("corners", [4, 12])
def test_a_line_cut_at_a_slanted_keep_out_is_sailed_on_from(layout, config, corners):
    # a line cut at a diamond's (or a 12-gon buoy's) edge ended inside it by the last digits,
    # and no transit could leave it: no plan at all ("no way from ...", exit 3)
    x, y = layout.pose[0, :2] + (9.0, 7.0)
    ang = np.linspace(0, 2 * np.pi, corners, endpoint=False) + 0.3
    buoy = Polygon(np.column_stack([x + 6 * np.cos(ang), y + 6 * np.sin(ang)]))
    zones = [*config.area.keep_outs, buoy]
    area = SurveyArea(
        config.area.boundary.exterior.coords[:-1], [z.exterior.coords[:-1] for z in zones]
    )
    plan = initial_plan(layout, config.survey, area, settings=config.settings)
    legs = [(ln.start, ln.end) for ln in plan.lines] + [tuple(map(tuple, w)) for w in plan.transits]
    assert all(LineString(leg).intersection(buoy).length == 0 for leg in legs)


def test_geojson_is_rfc7946_and_round_trips(first):
    site = Site(54.33, 10.17)
    doc = json.loads(json.dumps(geojson(first, site)))
    assert doc["type"] == "FeatureCollection" and "crs" not in doc
    lines = [f for f in doc["features"] if f["properties"]["kind"] == "line"]
    assert len(lines) == len(first.lines)
    for f in doc["features"]:
        assert f["type"] == "Feature" and f["geometry"]["type"] == "LineString"
        coords = np.array(f["geometry"]["coordinates"], float)
        assert coords.ndim == 2 and coords.shape[1] == 2 and len(coords) >= 2
        lon, lat = coords[:, 0], coords[:, 1]  # RFC 7946: longitude first
        assert np.all(np.abs(lat - 54.33) < 0.01) and np.all(np.abs(lon - 10.17) < 0.01)
    for f, ln in zip(lines, first.lines):
        (lon0, lat0), (lon1, lat1) = f["geometry"]["coordinates"]
        e, n, _ = geodetic2enu(site, [lat0, lat1], [lon0, lon1], [0.0, 0.0])
        np.testing.assert_allclose(np.c_[e, n], [ln.start, ln.end], atol=2e-3)


def test_gpx_routes(first):
    root = ET.fromstring(gpx(first, Site(54.33, 10.17)))
    ns = {"g": "http://www.topografix.com/GPX/1/1"}
    routes = root.findall("g:rte", ns)
    assert root.get("version") == "1.1" and len(routes) == len(first.lines)
    assert all(len(r.findall("g:rtept", ns)) >= 2 for r in routes)


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "arraycal", *map(str, args)], capture_output=True, text=True
    )


def test_plan_command_writes_its_files_and_refuses_bad_input(tmp_path, layout):
    from arraycal.io.passdir import write_layout

    lay = tmp_path / "layout.csv"
    write_layout(layout, lay)
    r = run("plan", "--array", lay, "--config", SITE, "--out", tmp_path / "p1")
    assert r.returncode == 0, r.stderr
    for f in ("plan.csv", "predicted.csv", "route.csv", "plan.json", "plan.geojson", "plan.gpx"):
        assert (tmp_path / "p1" / f).is_file(), f
    assert "worst sensor" in r.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text('format = "arraycal-plan/1"\n[area]\nboundary = [[0, 0], [1, 1]]\n')
    r = run("plan", "--array", lay, "--config", bad, "--out", tmp_path / "p2")
    assert r.returncode == 3 and "bad.toml" in r.stderr and "area.boundary" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "p2" / "plan.json").exists()
    # a key mistyped in a table is refused, not left at its default (a 20-min window ignored)
    bad.write_text('format = "arraycal-plan/1"\n[survey]\nbudget = 600.0\n')
    r = run("plan", "--array", lay, "--config", bad, "--out", tmp_path / "p2")
    assert r.returncode == 3 and "bad.toml" in r.stderr and r.stderr.count("\n") == 1
    assert "[survey] unknown key(s) 'budget' (did you mean 'budget_s'?)" in r.stderr
    assert not (tmp_path / "p2").exists()
    r = run("plan", "--array", tmp_path / "nope.csv", "--out", tmp_path / "p3")
    assert r.returncode == 3 and "nope.csv" in r.stderr
    (tmp_path / "sol.json").write_text('{"sensors": [{"sensor_id": "A001"}]}')
    r = run("plan", "--array", lay, "--solution", tmp_path / "sol.json", "--out", tmp_path / "p4")
    assert r.returncode == 3 and "sol.json" in r.stderr and "Traceback" not in r.stderr


def test_a_refused_plan_leaves_no_out_and_a_mistyped_setting_is_an_error(
    tmp_path, layout, monkeypatch
):
    import arraycal.api as api
    from arraycal.io.passdir import write_layout

    write_layout(layout, tmp_path / "layout.csv")

    def refuse(*_, **__):
        raise InputError("no way from (0, 0) to (1, 1) m inside the survey area")

    monkeypatch.setattr(api, "initial_plan", refuse)
    with pytest.raises(InputError, match="no way from"):
        api.plan_to_dir(tmp_path / "layout.csv", tmp_path / "p")
    assert not (tmp_path / "p").exists()  # (an empty one was left)
    with pytest.raises(TypeError, match="bugdet_s"):  # (ignored: the default budget planned)
        api.plan_to_dir(tmp_path / "layout.csv", tmp_path / "p", bugdet_s=10.0)


_KEYS = {
    "survey": ["speed_mps", "turn_s", "background_s", "sample_hz", "budget_s", "coil_z_m"],
    "target": ["position_m", "attitude_deg"],
    "coil": ["side_x_m", "side_y_m", "turns", "current_A"],
    "noise": ["grade", "sensor_nT", "nav_heading_deg", "bogus_key"],
    "followup": ["max_lines"],
    "site": ["lat_deg", "lon_deg", "height_m"],
}


_VALUES = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-5, 500),
    st.sampled_from(["low", "high", "x", ""]),
    st.booleans(),
    st.lists(st.floats(-200, 200), max_size=4),
)


_KEYS["area"] = ["boundary"]
_TABLES = st.fixed_dictionaries(
    {},
    optional={
        name: st.dictionaries(st.sampled_from([*keys, "nonsense"]), _VALUES, max_size=4)
        for name, keys in _KEYS.items()
    },
)


@settings(
    max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(tables=_TABLES)
def test_plan_file_reader_takes_or_refuses_any_table(tmp_path, tables):
    """Random plan files: read, or an InputError naming the file; never another exception."""
    path = tmp_path / "random.toml"
    text = 'format = "arraycal-plan/1"\n' + "".join(
        f"[{name}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in table.items())
        for name, table in tables.items()
    )
    path.write_text(text)
    try:
        cfg = read_plan_config(path)
    except InputError as err:
        assert "random.toml" in str(err)
    else:
        assert cfg.survey.speed_mps > 0 and cfg.settings.target_position_m > 0


def test_plan_map_colour_bar_labels_the_target_and_readable_steps(first, layout, config):
    import matplotlib.pyplot as plt

    from arraycal.plots import plan_map

    fig = plan_map(first, layout, config.area)
    bar = fig.axes[-1]
    labels = [t.get_text() for t in bar.get_yticklabels() if t.get_text()]
    plt.close(fig)
    assert "0.05 target" in labels and len(labels) >= 3, labels
    assert all(float(s.split()[0]) > 0 for s in labels)


def test_pooled_design_is_judged_by_the_joint_bound(first, layout, config):
    """With ``pooled`` the designs are scored as the plan's own prediction (``predict``, every
    sensor pooled on the shared parameters) judges them, not by each sensor's block alone (on
    the safe side): within the same window the design chosen leaves no more sensors short by
    that prediction, and fewer on this layout; and a design's target deficit by the pooled
    score is nowhere larger than by the block alone, and smaller in sum."""
    from arraycal.fisher import quick_cov, sensor_prior_information
    from arraycal.greedy import target_deficit
    from arraycal.plan import _state

    pooled = initial_plan(layout, config.survey, config.area, settings=config.settings, pooled=True)
    assert pooled.sailing_time_s <= config.settings.budget_s
    assert len(pooled.missing) < len(first.missing)
    info = line_information([ln.xy for ln in first.lines], layout.ids, layout.pose, config.survey)
    priors = [sensor_prior_information(config.survey, s) for s in layout.sigma_hz_m]
    alone, joint = (
        target_deficit(quick_cov(_state(info, priors, p)), config.settings) for p in (False, True)
    )
    assert np.all(joint <= alone + 1e-12) and joint.sum() < 0.9 * alone.sum()
