"""Field faults survived: dropped samples, monitor gaps, dead channels; determinism and the
estimator's invariances (property-based where cheap)."""

import dataclasses
import warnings

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arraycal.api import solve_passes
from arraycal.data import Series
from arraycal.errors import InputError
from arraycal.io.passdir import read_layout, read_pass, write_pass
from arraycal.io.streams import read_nav, read_sensors
from arraycal.reproduce import pose_errors
from arraycal.simulate import simulate

from .conftest import scenario

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")
SEEDS = (0, 1, 2)


def mean_error(runs):
    return np.mean([pose_errors(sol.sensors[0], truth.pose[0])[:2] for sol, truth in runs], axis=0)


def with_samples(p, keep):
    s = p.sensors["S1"]
    return dataclasses.replace(p, sensors={"S1": Series(s.time_s[keep], s.b_nT[keep])})


@pytest.fixture(scope="module")
def clean():
    data = [simulate(scenario(), "H-H(5)", seed=s) for s in SEEDS]
    return data, mean_error([(solve_passes(p), t) for p, t, _ in data])


def test_twenty_percent_of_samples_dropped_at_random_and_in_bursts(clean):
    data, ref = clean
    rng = np.random.default_rng(0)
    runs = []
    for passes, truth, _ in data:
        n = len(passes[0].sensors["S1"].time_s)
        keep = rng.random(n) > 0.10  # 10 % at random ...
        for start in rng.choice(n - 20, 5, replace=False):  # ... and 10 % in five bursts
            keep[start : start + n // 50] = False
        assert 0.75 < keep.mean() < 0.85
        runs.append((solve_passes([with_samples(passes[0], keep)]), truth))
    e = mean_error(runs)
    assert e[0] < 1.5 * ref[0] and e[1] < 1.5 * ref[1], (e, ref)


def test_a_minute_of_monitor_gap_is_handled_and_said(clean):
    data, ref = clean
    runs = []
    for passes, truth, _ in data:
        m = passes[0].monitor
        keep = (m.time_s < 95.0) | (m.time_s > 155.0)
        p = dataclasses.replace(passes[0], monitor=Series(m.time_s[keep], m.b_nT[keep]))
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            runs.append((solve_passes([p]), truth))
        assert any("monitor record (gaps 94.9-155.1 s)" in str(w.message) for w in caught)
    e = mean_error(runs)
    assert e[0] < 1.5 * ref[0] and e[1] < 1.5 * ref[1], (e, ref)


def test_a_dead_channel_is_flagged_and_the_others_solved(tmp_path):
    def two(d):
        d["sensors"].append({"id": "S2", "x_m": 8.0, "y_m": 6.0, "z_m": -25.0})

    passes, truth, _ = simulate(scenario(two), "H-H(5)", seed=4)
    p = passes[0]
    p.sensors["S2"] = Series(p.sensors["S2"].time_s, np.zeros_like(p.sensors["S2"].b_nT))
    write_pass(p, tmp_path / "p")
    q = read_pass(tmp_path / "p")
    assert list(q.sensors) == ["S1"] and "S2" in q.dead
    with pytest.warns(UserWarning, match="dead sensor"):
        sol = solve_passes([q])
    by = sol.by_id()
    assert by["S1"].status == "ok"
    assert by["S2"].status == "failed" and "implausible" in by["S2"].note


def test_constant_output_is_a_dead_channel(tmp_path):
    def two(d):
        d["sensors"].append({"id": "S2", "x_m": 8.0, "y_m": 6.0, "z_m": -25.0})

    passes, _, _ = simulate(scenario(two), "H-H(5)", seed=4)
    p = passes[0]
    p.sensors["S2"].b_nT[:] = [20000.0, 1000.0, -40000.0]
    write_pass(p, tmp_path / "p")
    assert "constant" in read_pass(tmp_path / "p").dead["S2"]


@pytest.fixture(scope="module")
def base_solution():
    passes, truth, layout = simulate(scenario(), "H-H(5)", seed=6)
    return passes, solve_passes(passes)


@settings(
    max_examples=4, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(dx=st.floats(-500, 500), dy=st.floats(-500, 500))
def test_moving_the_whole_scene_moves_the_solution(base_solution, dx, dy):
    passes, ref = base_solution
    p = passes[0]
    pose = p.nav.pose.copy()
    pose[:, 0] += dx
    pose[:, 1] += dy
    moved = dataclasses.replace(p, nav=dataclasses.replace(p.nav, pose=pose))
    s = solve_passes([moved]).sensors[0]
    r = ref.sensors[0]
    np.testing.assert_allclose(s.pose[:3], r.pose[:3] + [dx, dy, 0], atol=1e-4)
    np.testing.assert_allclose(s.pose[3:], r.pose[3:], atol=1e-6)
    np.testing.assert_allclose(s.sigma, r.sigma, rtol=1e-3)


def test_renaming_and_reordering_changes_nothing(tmp_path):
    def two(d):
        d["sensors"].append({"id": "S2", "x_m": 8.0, "y_m": 6.0, "z_m": -25.0, "heading_deg": 200})

    passes, _, _ = simulate(scenario(two), "H-H(5)", seed=7)
    ref = solve_passes(passes).by_id()
    p = passes[0]
    renamed = dataclasses.replace(p, sensors={"Z-two": p.sensors["S2"], "A-one": p.sensors["S1"]})
    write_pass(renamed, tmp_path / "p")
    lines = (tmp_path / "p" / "sensors.csv").read_text().splitlines()
    rng = np.random.default_rng(1)
    body = [lines[0]] + [lines[1 + k] for k in rng.permutation(len(lines) - 1)]
    # rows of different sensors interleaved in any order; each sensor's own rows stay in time
    body = [body[0]] + sorted(body[1:], key=lambda x: (float(x.split(",")[0]), rng.random()))
    (tmp_path / "p" / "sensors.csv").write_text("\n".join(body) + "\n")
    got = solve_passes([read_pass(tmp_path / "p")]).by_id()
    for old, new in (("S1", "A-one"), ("S2", "Z-two")):
        np.testing.assert_allclose(got[new].pose, ref[old].pose, atol=1e-7)
        np.testing.assert_allclose(got[new].sigma, ref[old].sigma, rtol=1e-6)


ids = st.text("ABCXYZ0123456789-_", min_size=1, max_size=8)
row = st.tuples(ids, st.floats(-1e4, 1e4), st.floats(-1e4, 1e4), st.floats(-5000, -0.01))


@settings(max_examples=50, deadline=None)
@given(
    rows=st.lists(row, min_size=1, max_size=10, unique_by=lambda r: r[0]),
    order=st.permutations(["sensor_id", "x_m", "y_m", "z_m"]),
    comment=st.booleans(),
)
def test_layout_reader_round_trips_any_valid_file(tmp_path_factory, rows, order, comment):
    f = tmp_path_factory.mktemp("lay") / "layout.csv"
    values = {
        "sensor_id": [r[0] for r in rows],
        "x_m": [r[1] for r in rows],
        "y_m": [r[2] for r in rows],
        "z_m": [r[3] for r in rows],
    }
    text = ("# a comment\n" if comment else "") + ",".join(order) + "\n"
    for k in range(len(rows)):
        text += (
            ",".join(str(values[c][k]) if c == "sensor_id" else repr(values[c][k]) for c in order)
            + "\n"
        )
    f.write_text(text)
    lay = read_layout(f)
    assert lay.ids == values["sensor_id"]
    np.testing.assert_array_equal(lay.pose[:, 2], values["z_m"])


@settings(max_examples=50, deadline=None)
@given(junk=st.text(min_size=1, max_size=30), where=st.integers(1, 3))
def test_layout_reader_refuses_junk_with_an_input_error(tmp_path_factory, junk, where):
    f = tmp_path_factory.mktemp("lay") / "layout.csv"
    lines = ["sensor_id,x_m,y_m,z_m", "A,1,2,-30", "B,3,4,-20", "C,5,6,-25"]
    lines[where] = lines[where].rsplit(",", 1)[0] + "," + junk
    f.write_text("\n".join(lines) + "\n")
    try:
        lay = read_layout(f)
    except InputError as err:
        assert str(err).startswith(str(f))
    else:  # the junk happened to be a valid negative depth (or more fields were dropped)
        assert np.all(lay.pose[:, 2] < 0)


nav_row = st.tuples(
    st.floats(-1e3, 1e3),
    st.floats(-1e3, 1e3),
    st.floats(-5, 5),
    st.floats(0, 359.9),
    st.floats(-30, 30),
    st.floats(-40, 40),
    st.sampled_from([0.0, 25.0, -25.0]),
)


@settings(max_examples=40, deadline=None)
@given(
    rows=st.lists(nav_row, min_size=2, max_size=30),
    extra=st.booleans(),
    order=st.permutations(
        ["time_s", "x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg", "current_A"]
    ),
)
def test_nav_reader_round_trips_any_valid_file(tmp_path_factory, rows, extra, order):
    rows[0] = rows[0][:6] + (25.0,)  # the coil is on at least once
    f = tmp_path_factory.mktemp("nav") / "nav.csv"
    names = ["x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg", "current_A"]
    header = list(order) + (["quality"] if extra else [])
    text = ",".join(header) + "\n"
    for k, r in enumerate(rows):
        values = dict(zip(names, r, strict=True), time_s=0.5 * k)
        text += ",".join(repr(values[c]) for c in order) + (",fix" if extra else "") + "\n"
    f.write_text(text)
    try:
        nav = read_nav(f)
    except InputError as err:  # only the radians heuristic may refuse a valid-looking file
        assert "radians" in str(err)
        return
    np.testing.assert_array_equal(nav.time_s, 0.5 * np.arange(len(rows)))
    np.testing.assert_allclose(np.degrees(nav.pose[:, 3]), [r[3] for r in rows], atol=1e-9)
    np.testing.assert_array_equal(nav.current_A, [r[6] for r in rows])


@settings(max_examples=60, deadline=None)
@given(junk=st.text(min_size=1, max_size=20), row=st.integers(1, 4), col=st.integers(0, 7))
def test_nav_reader_refuses_junk_with_an_input_error(tmp_path_factory, junk, row, col):
    f = tmp_path_factory.mktemp("nav") / "nav.csv"
    lines = ["time_s,x_m,y_m,z_m,heading_deg,pitch_deg,roll_deg,current_A"] + [
        f"{k},1,2,0,{40 + k},1,2,25" for k in range(5)
    ]
    cells = lines[row].split(",")
    cells[col] = junk
    lines[row] = ",".join(cells)
    f.write_text("\n".join(lines) + "\n")
    try:
        read_nav(f)
    except InputError as err:
        assert str(err).startswith(str(f))


def test_an_interrupted_solve_leaves_no_finished_solution(tmp_path, monkeypatch):
    import arraycal.io.solution as solution

    passes, _, _ = simulate(scenario(), "H-H(5)", seed=8)
    write_pass(passes[0], tmp_path / "p")
    real = solution.write_text

    def interrupted(path, text):
        if path.name == "solution.json":
            raise KeyboardInterrupt
        real(path, text)

    monkeypatch.setattr(solution, "write_text", interrupted)
    from arraycal.api import solve_dirs

    with pytest.raises(KeyboardInterrupt):
        solve_dirs([tmp_path / "p"], tmp_path / "out")
    assert not (tmp_path / "out" / "solution.json").exists()
    assert not list((tmp_path / "out").glob(".*tmp"))  # no temporary left behind
    assert not list((tmp_path / "p").glob("solution*"))  # nothing written into the input


def test_sensors_logged_at_the_same_times_share_one_read_only_array_of_them(tmp_path):
    # A and C at the same epochs, B at its own: A and C hold one array (not a view each of the
    # file's column), read-only; B its own times; every value as in the file
    f = tmp_path / "sensors.csv"
    rows = ["time_s,sensor_id,bx_nT,by_nT,bz_nT"]
    for sid, t0 in (("A", 0.0), ("B", 0.1), ("C", 0.0)):
        rows += [f"{t0 + k},{sid},{20000 + k},1,{40000 - k}" for k in range(5)]
    f.write_text("\n".join(rows) + "\n")
    got = read_sensors(f)
    assert got["A"].time_s is got["C"].time_s
    assert not got["A"].time_s.flags.writeable
    assert not np.shares_memory(got["A"].time_s, got["B"].time_s)
    np.testing.assert_array_equal(got["A"].time_s, np.arange(5.0))
    np.testing.assert_array_equal(got["B"].time_s, np.arange(5.0) + 0.1)
    np.testing.assert_array_equal(got["C"].b_nT[:, 0], 20000 + np.arange(5))
    # no two alike: each keeps its view of the file's times
    f.write_text("\n".join(rows[:11]) + "\n")
    got = read_sensors(f)
    assert got["A"].time_s.base is got["B"].time_s.base is not None


def test_sensor_rows_in_any_order_read_as_their_sensors_series(tmp_path):
    # the rows of two sensors interleaved (sensor B first): each sensor's rows in file order,
    # the sensors in order of first appearance, and an error names the file's own line
    f = tmp_path / "sensors.csv"
    rows = ["time_s,sensor_id,bx_nT,by_nT,bz_nT"]
    for k in range(6):
        rows += [f"{k},B,{20000 + k},1,{40000 - k}", f"{k + 0.5},A,{21000 + k},2,{41000 - k}"]
    f.write_text("\n".join(rows) + "\n")
    got = read_sensors(f)
    assert list(got) == ["B", "A"]
    np.testing.assert_array_equal(got["A"].time_s, np.arange(6) + 0.5)
    np.testing.assert_array_equal(got["A"].b_nT[:, 0], 21000 + np.arange(6))
    np.testing.assert_array_equal(got["B"].b_nT[:, 2], 40000 - np.arange(6))
    rows[8] = "2.5,A,1,2,3"  # (line 9: A's time repeated, after A's row at line 7)
    rows[6] = "2.5,A,21002,2,40998"
    f.write_text("\n".join(rows) + "\n")
    with pytest.raises(
        InputError, match=r"sensors.csv, line 9, .*: duplicate time_s 2.5 after 2.5 for sensor .A.$"
    ):
        read_sensors(f)
