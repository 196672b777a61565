"""The file contract: round trips, files from another program, refusals that name the line."""

import csv

import numpy as np
import pytest

from arraycal.errors import InputError
from arraycal.estimate import solve
from arraycal.frames import angle_diff_deg
from arraycal.io.csvfile import read_table
from arraycal.io.passdir import read_layout, read_pass, write_pass
from arraycal.prepare import classify_coil, prepare
from arraycal.simulate import simulate

from .conftest import scenario


@pytest.fixture(scope="module")
def sim():
    return simulate(scenario(), "H-H(5)", seed=4)


def test_round_trip_simulate_files_read_gives_the_same_arrays(sim, tmp_path):
    passes, _, _ = sim
    p = passes[0]
    write_pass(p, tmp_path / "pass1")
    q = read_pass(tmp_path / "pass1")
    assert q.coil == p.coil and q.sensor_lag_s == p.sensor_lag_s
    np.testing.assert_array_equal(q.nav.time_s, p.nav.time_s)
    np.testing.assert_allclose(q.nav.pose, p.nav.pose, rtol=1e-15, atol=1e-15)
    np.testing.assert_array_equal(q.nav.current_A, p.nav.current_A)
    assert list(q.sensors) == list(p.sensors)
    for sid in p.sensors:
        np.testing.assert_array_equal(q.sensors[sid].b_nT, p.sensors[sid].b_nT)
        np.testing.assert_array_equal(q.sensors[sid].time_s, p.sensors[sid].time_s)
    np.testing.assert_array_equal(q.monitor.b_nT, p.monitor.b_nT)


def write_foreign(p, d, t0=1.4e9 + 0.037):
    """Write a pass as another program might: other column order, extra columns, comments, GPS
    seconds, other sensor ids, lines of text written with the csv module (not arraycal's writer)."""
    d.mkdir()
    (d / "pass.toml").write_text(
        'format = "arraycal-pass/1"\n[coil]\nside_x_m = 1.8\n'
        f"side_y_m = 1.8\nturns = 200\n[timing]\nsensor_lag_s = "
        f'{p.sensor_lag_s}\n[extra]\nvessel = "RV Test"\n'
    )
    with open(d / "nav.csv", "w", newline="") as f:
        f.write("# exported by navlogger 2.1\n# GPS seconds\n")
        w = csv.writer(f)
        w.writerow(
            [
                "current_A",
                "quality",
                "roll_deg",
                "pitch_deg",
                "heading_deg",
                "z_m",
                "y_m",
                "x_m",
                "time_s",
            ]
        )
        for t, pose, c in zip(p.nav.time_s, p.nav.pose, p.nav.current_A):
            w.writerow(
                [
                    f"{c:.3f}",
                    "fix",
                    *(f"{np.degrees(a):.5f}" for a in pose[:2:-1]),
                    *(f"{x:.4f}" for x in pose[2::-1]),
                    f"{t + t0:.4f}",
                ]
            )
    with open(d / "sensors.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["sensor_id", "time_s", "bz_nT", "by_nT", "bx_nT", "temp_C"])
        for sid, s in p.sensors.items():
            for t, b in zip(s.time_s, s.b_nT):
                w.writerow([f"mag {sid}", f"{t + t0:.4f}", *(f"{x:.3f}" for x in b[::-1]), "4.1"])
    with open(d / "monitor.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["time_s", "bu_nT", "bn_nT", "be_nT"])
        for t, b in zip(p.monitor.time_s, p.monitor.b_nT):
            w.writerow([f"{t + t0:.4f}", *(f"{x:.3f}" for x in b[::-1])])


def test_data_from_another_program_at_other_rates_is_solved_to_paper_accuracy(tmp_path):
    def rates(d):  # navigation at 10 Hz, sensors at 5 Hz, monitor at 2 Hz
        d["configs"]["H-H(5)"].update(nav_hz=10.0, sensor_hz=5.0, monitor_hz=2.0)
        d["geomagnetic"]["random_nT"] = 0.5

    passes, truth, _ = simulate(scenario(rates), "H-H(5)", seed=3)
    write_foreign(passes[0], tmp_path / "p")
    q = read_pass(tmp_path / "p")
    assert list(q.sensors) == ["mag S1"]
    assert q.nav.time_s.size == 2 * q.sensors["mag S1"].time_s.size - 1
    sol = solve(prepare([q]))
    s = sol.sensors[0]
    assert s.status == "ok"
    assert np.linalg.norm(s.pose[:3] - truth.pose[0, :3]) < 0.05
    assert (
        np.abs(angle_diff_deg(np.degrees(s.pose[3:]), np.degrees(truth.pose[0, 3:]))).max() < 0.15
    )


def test_switching_edges_are_left_out():
    from arraycal.data import Nav

    t = np.arange(0, 10.01, 0.2)
    cur = np.where((t >= 4) & (t <= 6), 25.0, 0.0)
    nav = Nav(t, np.zeros((t.size, 6)), cur)
    ts = np.arange(0.1, 10, 0.2)
    state = classify_coil(nav, ts, 0.2)
    on = ts[state == 1]
    off = ts[state == 0]
    left_out = ts[state == -1]
    assert on.min() >= 4.0 and on.max() <= 6.0
    np.testing.assert_allclose(left_out, [3.9, 6.1])
    assert np.all((off < 4) | (off > 6))


def test_lag_is_subtracted(sim):
    passes, _, _ = sim
    obs = prepare(passes)[0]
    stamps = np.round(passes[0].sensors["S1"].time_s, 9)
    assert passes[0].sensor_lag_s == 0.1
    assert np.isin(np.round(obs.time_s + 0.1, 9), stamps).all()


def test_comments_order_and_unknown_columns(tmp_path):
    f = tmp_path / "layout.csv"
    f.write_text(
        "# nominal array\n#\nnote,z_m,y_m,x_m,sensor_id\nfirst,-30,2,1,A\nsecond,-25,4,3,B\n"
    )
    lay = read_layout(f)
    assert lay.ids == ["A", "B"]
    np.testing.assert_array_equal(lay.pose[:, :3], [[1, 2, -30], [3, 4, -25]])
    assert np.isnan(lay.pose[:, 3:]).all()


@pytest.mark.parametrize(
    "text,message",
    [
        ("sensor_id,x_m,y_m,z_m\nA,1,2,-30\nA,1,2,-30\n", "line 3, column 'sensor_id': duplicate"),
        ("sensor_id,x_m,y_m,z_m\nA,1,x,-30\n", "line 2, column 'y_m': not a number"),
        ("sensor_id,x_m,y_m,z_m\nA,1,nan,-30\n", "line 2, column 'y_m': not a finite number"),
        ("sensor_id,x_m,y_m,z_m\nA,1,2,3\n", "line 2, column 'z_m'"),
        ("sensor_id,x_m,y_m\nA,1,2\n", "missing column 'z_m'"),
        ("sensor_id,x_m,y_m,z_m\nA,1,2\n", "line 2: 3 fields, header has 4"),
        ("", "empty file"),
        ("sensor_id,x_m,y_m,z_m\n", "no data rows"),
    ],
)
def test_bad_layouts_are_refused_naming_the_line(tmp_path, text, message):
    f = tmp_path / "layout.csv"
    f.write_text(text)
    with pytest.raises(InputError) as err:
        read_layout(f)
    assert str(err.value).startswith(str(f))
    assert message in str(err.value)


def test_backwards_time_names_the_line(sim, tmp_path):
    passes, _, _ = sim
    write_pass(passes[0], tmp_path / "p")
    lines = (tmp_path / "p" / "nav.csv").read_text().splitlines()
    lines[10], lines[11] = lines[11], lines[10]
    (tmp_path / "p" / "nav.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=r"nav.csv, line 12, column 'time_s': backwards"):
        read_pass(tmp_path / "p")


def test_microtesla_is_refused(sim, tmp_path):
    passes, _, _ = sim
    p = passes[0]
    p.sensors["S1"].b_nT = p.sensors["S1"].b_nT / 1000
    write_pass(p, tmp_path / "p")
    with pytest.raises(InputError, match="implausible.*microtesla"):
        read_pass(tmp_path / "p")
    p.sensors["S1"].b_nT = p.sensors["S1"].b_nT * 1000


def test_wrong_format_version(sim, tmp_path):
    write_pass(sim[0][0], tmp_path / "p")
    (tmp_path / "p" / "pass.toml").write_text('format = "arraycal-pass/9"\n')
    with pytest.raises(InputError, match="pass.toml: format"):
        read_pass(tmp_path / "p")


def test_read_table_keeps_line_numbers(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text("# c\n\na,b\n1,2\n\n3,4\n")
    t = read_table(f)
    assert list(t.lines) == [4, 6]
