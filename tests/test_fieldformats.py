# ruff: noqa: E501  (POS_BY_HAND keeps RTKLIB's own line layout)
"""Field data as crews have it: geodetic coordinates, IAGA-2002 monitor files, RTKLIB .pos
navigation with an attitude log, lever arm and mounting, declared clock offsets.

The example files are written by the project's own writers (``arraycal.io.iaga``,
``arraycal.io.rtklib``) from simulated passes, or by hand in this file (RTKLIB's own header)."""

import shutil
import warnings
from datetime import datetime

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arraycal.api import solve_dirs
from arraycal.errors import InputError
from arraycal.frames import world2body_matrix
from arraycal.geodesy import Site, enu2geodetic, geodetic2enu
from arraycal.io.csvfile import write_csv
from arraycal.io.iaga import read_iaga2002, write_iaga2002
from arraycal.io.passdir import read_layout, read_pass, write_layout, write_pass
from arraycal.io.rtklib import read_pos, write_pos
from arraycal.simulate import simulate

from .conftest import scenario, toml_value

SITE = Site(54.33, 10.17, 41.5)
ORIGIN = datetime(2024, 3, 1)
pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")


@settings(max_examples=60, deadline=None)
@given(
    lat=st.floats(-80, 80),
    lon=st.floats(-179.9, 179.9),
    xyz=st.lists(st.floats(-5000, 5000), min_size=3, max_size=3),
)
def test_geodetic_round_trip_to_a_millimetre(lat, lon, xyz):
    site = Site(lat, lon, 30.0)
    x, y, z = xyz[0], xyz[1], xyz[2] / 50
    back = geodetic2enu(site, *enu2geodetic(site, x, y, z))
    np.testing.assert_allclose(np.ravel(back), [x, y, z], atol=1e-3)


def test_enu_axes_point_east_north_up():
    lat, lon, h = enu2geodetic(SITE, [100.0, 0.0, 0.0], [0.0, 100.0, 0.0], [0.0, 0.0, 10.0])
    assert lon[0] > SITE.lon_deg and abs(lat[0] - SITE.lat_deg) < 1e-5  # east
    assert lat[1] > SITE.lat_deg and abs(lon[1] - SITE.lon_deg) < 1e-9  # north
    assert abs(h[2] - SITE.height_m - 10.0) < 1e-6  # up


@pytest.mark.parametrize("elements", ["XYZ", "HDZ"])
def test_iaga_write_read_round_trip(tmp_path, elements):
    t = np.arange(0.0, 20.0, 0.2) + 36000.0
    rng = np.random.default_rng(0)
    b = np.array([-3000.0, 33800.0, -36800.0]) + rng.normal(0, 5, (t.size, 3))
    b[7] = np.nan  # a missing sample
    write_iaga2002(tmp_path / "m.iaga", t, b, origin_utc=ORIGIN, elements=elements)
    text = (tmp_path / "m.iaga").read_text()
    assert "99999.00" in text and text.splitlines()[0].endswith("|")
    tr, br = read_iaga2002(tmp_path / "m.iaga", ORIGIN)
    keep = np.isfinite(b).all(axis=1)
    np.testing.assert_allclose(tr, t[keep], atol=1e-6)
    np.testing.assert_allclose(br, b[keep], atol=0.02 if elements == "XYZ" else 0.1)


def test_iaga_reads_an_observatory_file_written_by_hand(tmp_path):
    """Header and records as observatories publish them: one-minute HDZF, D in minutes."""
    text = "\n".join(
        [
            " Format                 IAGA-2002                                    |",
            " Source of Data         Hand written for arraycal's tests            |",
            " IAGA Code              WNG                                          |",
            " Reported               HDZF                                         |",
            " Data Interval Type     1-minute (00:15-01:45)                       |",
            " # D is in minutes of arc                                            |",
            "DATE       TIME         DOY     WNGH      WNGD      WNGZ      WNGF   |",
            "2024-03-01 00:00:00.000 061     18000.00    180.00  46000.00  49396.36",
            "2024-03-01 00:01:00.000 061     18001.00    180.00  46001.00  88888.00",
            "2024-03-01 00:02:00.000 061     99999.00  99999.00  99999.00  99999.00",
        ]
    )
    (tmp_path / "wng.min").write_text(text + "\n")
    t, b = read_iaga2002(tmp_path / "wng.min", ORIGIN)
    np.testing.assert_allclose(t, [0.0, 60.0])  # the all-missing record is left out
    d = np.radians(3.0)  # 180 minutes of arc, east
    np.testing.assert_allclose(b[0], [18000 * np.sin(d), 18000 * np.cos(d), -46000], atol=1e-6)


POS_BY_HAND = """\
% program   : RTKPOST ver.2.4.3 b34
% inp file  : rover.obs
% pos mode  : kinematic
% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)
%  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio
2024/03/01 10:00:00.000   54.330000000   10.170000000    41.5000   1  12   0.0040   0.0035   0.0090   0.0010  -0.0006  -0.0012   1.00   42.3
2024/03/01 10:00:00.200   54.330001000   10.170001000    41.5100   2  12   0.0400   0.0350   0.0900   0.0010  -0.0006  -0.0012   1.20    2.1
2024/03/01 10:00:00.400   54.330002000   10.170002000    41.5200   5   8   1.2000   1.1000   2.5000   0.0010  -0.0006  -0.0012   0.00    0.0
"""


def test_rtklib_pos_written_by_hand(tmp_path):
    (tmp_path / "rover.pos").write_text(POS_BY_HAND)
    t, lat, lon, h, q = read_pos(tmp_path / "rover.pos", ORIGIN)
    np.testing.assert_allclose(t, 36000 + np.array([0.0, 0.2, 0.4]))
    np.testing.assert_allclose(lat, [54.33, 54.330001, 54.330002])
    assert list(q) == [1, 2, 5] and h[2] == pytest.approx(41.52)


def test_rtklib_week_tow_and_ecef(tmp_path):
    import pymap3d

    x, y, z = pymap3d.geodetic2ecef(54.33, 10.17, 41.5)
    week, tow = 2303, 432000.0  # 2024-03-01 00:00:00 GPST: Friday of GPS week 2303
    (tmp_path / "e.pos").write_text(
        "%  GPST          x-ecef(m)      y-ecef(m)      z-ecef(m)   Q  ns\n"
        f"{week} {tow:.3f} {x:.4f} {y:.4f} {z:.4f} 1 10\n"
    )
    t, lat, lon, h, q = read_pos(tmp_path / "e.pos", ORIGIN)
    assert t[0] == pytest.approx(0.0) and lat[0] == pytest.approx(54.33, abs=1e-8)
    assert h[0] == pytest.approx(41.5, abs=1e-3)


def _valid_iaga(tmp_path):
    t = np.arange(0.0, 4.0, 1.0)
    write_iaga2002(
        tmp_path / "v.iaga", t, np.tile([-3000.0, 33800.0, -36800.0], (4, 1)), origin_utc=ORIGIN
    )
    return (tmp_path / "v.iaga").read_text().splitlines()


@settings(
    max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_readers_refuse_broken_files_with_an_input_error(tmp_path, data):
    """Random valid and broken IAGA-2002 and .pos files: either read, or InputError."""
    for name, lines, reader in (
        ("x.iaga", _valid_iaga(tmp_path), lambda p: read_iaga2002(p, ORIGIN)),
        ("x.pos", POS_BY_HAND.splitlines(), lambda p: read_pos(p, ORIGIN)),
    ):
        k = data.draw(st.integers(0, len(lines) - 1))
        how = data.draw(st.sampled_from(["keep", "drop", "cut", "garbage", "swap"]))
        broken = list(lines)
        if how == "drop":
            del broken[k]
        elif how == "cut":
            broken[k] = broken[k][: data.draw(st.integers(0, len(broken[k])))]
        elif how == "garbage":
            broken[k] = data.draw(st.text(max_size=40))
        elif how == "swap" and k + 1 < len(broken):
            broken[k], broken[k + 1] = broken[k + 1], broken[k]
        path = tmp_path / name
        path.write_text("\n".join(broken) + "\n", encoding="utf-8", errors="replace")
        try:
            t, *_ = reader(path)
            assert np.all(np.diff(t) > 0)
        except InputError as err:
            assert str(path) in str(err)


def _field_pass(src, dst, lever, mount_deg=(0.0, 0.0, 0.0), gpst=18.0, latency=0.25):
    """Rewrite the ENU pass ``src`` as a crew would get it: RTKLIB .pos of the antenna (a lever
    arm away from the coil centre) in GPST (18 s ahead of UTC in 2024, which arraycal takes
    off by itself) stamped ``latency`` s late (declared in offset_s.nav), an attitude log, an
    IAGA-2002 monitor."""
    p = read_pass(src)
    dst.mkdir(parents=True)
    shutil.copy(src / "sensors.csv", dst / "sensors.csv")
    att = p.nav.pose[:, 3:]
    c_gb = world2body_matrix(att[:, 0], att[:, 1], att[:, 2])
    antenna = p.nav.pose[:, :3] - np.einsum("nji,j->ni", c_gb, np.asarray(lever))
    lat, lon, h = enu2geodetic(SITE, antenna[:, 0], antenna[:, 1], antenna[:, 2])
    t_pos = p.nav.time_s + gpst + latency
    write_pos(
        dst / "rover.pos",
        t_pos,
        lat_deg=lat,
        lon_deg=lon,
        height_m=h,
        quality=np.ones(lat.size),
        origin=ORIGIN,
    )
    write_csv(
        dst / "attitude.csv",
        {
            "time_s": p.nav.time_s,
            "heading_deg": np.degrees(att[:, 0]),
            "pitch_deg": np.degrees(att[:, 1]),
            "roll_deg": np.degrees(att[:, 2]),
            "current_A": p.nav.current_A,
        },
    )
    write_iaga2002(dst / "mon.iaga", p.monitor.time_s, p.monitor.b_nT, origin_utc=ORIGIN)
    noise = "\n".join(f"{k} = {v!r}" for k, v in p.noise.to_table().items())
    (dst / "pass.toml").write_text(
        f"""format = "arraycal-pass/1"
[coil]
side_x_m = {p.coil.side_x_m}
side_y_m = {p.coil.side_y_m}
turns = {p.coil.turns}
lever_arm_m = {list(map(float, lever))}
mounting_deg = {list(map(float, mount_deg))}
[timing]
sensor_lag_s = {p.sensor_lag_s}
[site]
lat_deg = {SITE.lat_deg}
lon_deg = {SITE.lon_deg}
height_m = {SITE.height_m}
[nav]
file = "rover.pos"
format = "rtklib"
attitude = "attitude.csv"
[monitor]
file = "mon.iaga"
format = "iaga2002"
[time]
origin_utc = "{ORIGIN.isoformat()}"
offset_s = {{ nav = {-latency} }}
[noise]
{noise}
"""
    )
    return p


def test_gpst_to_utc_false_takes_pos_times_as_written(tmp_path):
    """With [time] gpst_to_utc = false the leap seconds are the user's (offset_s.nav, the old
    way): the navigation is the same as with arraycal applying them."""
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=4)
    write_pass(passes[0], tmp_path / "enu")
    _field_pass(tmp_path / "enu", tmp_path / "auto", (0.0, 0.0, 0.0))
    shutil.copytree(tmp_path / "auto", tmp_path / "byhand")
    toml = (tmp_path / "byhand" / "pass.toml").read_text()
    (tmp_path / "byhand" / "pass.toml").write_text(
        toml.replace("nav = -0.25", "nav = -18.25").replace("[time]", "[time]\ngpst_to_utc = false")
    )
    a, b = read_pass(tmp_path / "auto"), read_pass(tmp_path / "byhand")
    np.testing.assert_allclose(b.nav.time_s, a.nav.time_s, atol=1e-9)
    np.testing.assert_allclose(a.nav.time_s, passes[0].nav.time_s, atol=1e-6)
    (tmp_path / "byhand" / "pass.toml").write_text(
        toml.replace("[time]", "[time]\ngpst_to_utc = 1")
    )
    with pytest.raises(InputError, match="gpst_to_utc"):
        read_pass(tmp_path / "byhand")


def test_monitor_baseline_declared_in_pass_toml(tmp_path):
    """A variation HDZ monitor without its '# DECBAS' comment is refused naming the file; the
    baseline declared in [monitor] makes it read as the full file would."""
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=4)
    p = passes[0]
    write_pass(p, tmp_path / "enu")
    _field_pass(tmp_path / "enu", tmp_path / "f", (0.0, 0.0, 0.0))
    mon = tmp_path / "f" / "mon.iaga"
    write_iaga2002(
        mon, p.monitor.time_s, p.monitor.b_nT, origin_utc=ORIGIN, elements="HDZ", decbas=5527
    )
    np.testing.assert_allclose(read_pass(tmp_path / "f").monitor.b_nT, p.monitor.b_nT, atol=0.1)
    mon.write_text("".join(ln for ln in mon.read_text().splitlines(True) if "DECBAS" not in ln))
    with pytest.raises(InputError, match="DECBAS") as err:
        read_pass(tmp_path / "f")
    assert "mon.iaga" in str(err.value)
    toml = (tmp_path / "f" / "pass.toml").read_text()
    (tmp_path / "f" / "pass.toml").write_text(
        toml.replace('format = "iaga2002"', 'format = "iaga2002"\ndeclination_baseline_min = 552.7')
    )
    np.testing.assert_allclose(read_pass(tmp_path / "f").monitor.b_nT, p.monitor.b_nT, atol=0.1)


def test_lever_arm_moves_the_reference_point_to_the_coil(tmp_path):
    sc = scenario()
    passes, _, _ = simulate(sc, "H-H(5)", seed=4)
    write_pass(passes[0], tmp_path / "enu")
    lever = (0.3, -1.5, -0.6)
    p = _field_pass(tmp_path / "enu", tmp_path / "field", lever)
    q = read_pass(tmp_path / "field")
    np.testing.assert_allclose(q.nav.time_s, p.nav.time_s, atol=1e-6)
    np.testing.assert_allclose(q.nav.pose[:, :3], p.nav.pose[:, :3], atol=2e-3)
    np.testing.assert_allclose(q.nav.pose[:, 3:], np.unwrap(p.nav.pose[:, 3:], axis=0), atol=1e-9)


def test_solve_from_field_formats_matches_the_enu_solve(tmp_path):
    """The same pass as geodetic RTKLIB navigation (GPST, lever arm) + attitude log + IAGA-2002
    monitor, with a geodetic layout: the solution matches the ENU solve."""
    sc = scenario()
    passes, _, layout = simulate(sc, "H-H(5)", seed=5)
    write_pass(passes[0], tmp_path / "enu")
    write_layout(layout, tmp_path / "layout.csv")
    _field_pass(tmp_path / "enu", tmp_path / "field", (0.2, -1.0, -0.5))
    lat, lon, _ = enu2geodetic(SITE, layout.pose[:, 0], layout.pose[:, 1], 0.0)
    write_csv(
        tmp_path / "layout_geo.csv",
        {
            "sensor_id": np.array(layout.ids, dtype=object),
            "lat_deg": lat,
            "lon_deg": lon,
            "depth_m": -layout.pose[:, 2],
            "sigma_h_m": layout.sigma_hz_m[:, 0],
            "sigma_z_m": layout.sigma_hz_m[:, 1],
        },
    )
    geo_layout = read_layout(tmp_path / "layout_geo.csv", SITE)
    np.testing.assert_allclose(geo_layout.pose[:, :3], layout.pose[:, :3], atol=2e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = solve_dirs([tmp_path / "enu"], tmp_path / "sa")
        b = solve_dirs([tmp_path / "field"], tmp_path / "sb")
    sa, sb = a.sensors[0], b.sensors[0]
    np.testing.assert_allclose(sb.pose[:3], sa.pose[:3], atol=2e-3)
    np.testing.assert_allclose(np.degrees(sb.pose[3:]), np.degrees(sa.pose[3:]), atol=5e-3)
    text = (tmp_path / "sb" / "solution.csv").read_text()
    assert "lat_deg" in text and "lon_deg" in text


def test_clear_errors_for_field_inputs(tmp_path):
    sc = scenario()
    passes, _, _ = simulate(sc, "H-H(5)", seed=6)
    write_pass(passes[0], tmp_path / "enu")
    _field_pass(tmp_path / "enu", tmp_path / "f", (0.0, 0.0, 0.0))
    toml = (tmp_path / "f" / "pass.toml").read_text()
    cases = {
        "no origin": (toml.replace('origin_utc = "2024-03-01T00:00:00"\n', ""), "origin_utc"),
        "bad format": (toml.replace('format = "iaga2002"', 'format = "cdf"'), "iaga2002"),
        "no overlap": (toml.replace("nav = -0.25", "nav = 5000.0"), "do not overlap"),
        "leaps twice": (toml.replace("nav = -0.25", "nav = -18.0"), "leap seconds"),
        "bad lever": (
            toml.replace("lever_arm_m = [0.0, 0.0, 0.0]", "lever_arm_m = [1, 2]"),
            "lever_arm_m",
        ),
    }
    for name, (text, expect) in cases.items():
        d = tmp_path / name.replace(" ", "_")
        shutil.copytree(tmp_path / "f", d)
        (d / "pass.toml").write_text(text)
        with pytest.raises(InputError, match=expect):
            read_pass(d)


def test_a_monitor_file_of_another_day_is_named_in_the_refusal(tmp_path):
    # the refusal named monitor.csv, a file the pass does not have
    from arraycal.api import solve_dirs

    passes, _, _ = simulate(scenario(), "H-H(5)", seed=6)
    write_pass(passes[0], tmp_path / "enu")
    _field_pass(tmp_path / "enu", tmp_path / "f", (0.0, 0.0, 0.0))
    toml = (tmp_path / "f" / "pass.toml").read_text()
    (tmp_path / "f" / "pass.toml").write_text(
        toml.replace("offset_s = { nav = -0.25 }", "offset_s = { nav = -0.25, monitor = -86400.0 }")
    )
    with pytest.raises(InputError, match="monitor covers -86") as err:
        solve_dirs([tmp_path / "f"], tmp_path / "s")
    assert str(err.value).startswith(f"{tmp_path / 'f' / 'mon.iaga'}: ")


def test_pos_heights_above_the_geoid_need_the_separation_and_a_tall_mast_is_fine(tmp_path):
    # rtkpost's out-height = geodetic read as ellipsoidal put every sensor 40 m deep, status ok
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=6)
    write_pass(passes[0], tmp_path / "enu")
    _field_pass(tmp_path / "enu", tmp_path / "f", (0.0, -2.0, -18.0))  # the antenna 18 m up
    want = read_pass(tmp_path / "f").nav  # (the coil on the surface, its antenna not)
    lines = (tmp_path / "f" / "rover.pos").read_text().splitlines()
    k = next(i for i, ln in enumerate(lines) if ln.startswith("% GPST"))
    lines.insert(k, "% (lat/lon/height=WGS84/geodetic,Q=1:fix,2:float,3:sbas,4:dgps,5:single)")
    for i in range(k + 2, len(lines)):
        f = lines[i].split()
        lines[i] = " ".join(f[:4] + [f"{float(f[4]) - 40.1:.4f}"] + f[5:])
    (tmp_path / "f" / "rover.pos").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match=f"rover.pos, line {k + 1}: heights are above the geoid"):
        read_pass(tmp_path / "f")
    toml = (tmp_path / "f" / "pass.toml").read_text()
    (tmp_path / "f" / "pass.toml").write_text(
        toml.replace("[nav]\n", "[nav]\ngeoid_separation_m = 40.1\n")
    )
    got = read_pass(tmp_path / "f").nav
    np.testing.assert_allclose(got.pose[:, :3], want.pose[:, :3], atol=2e-4)


def test_monitor_named_on_the_command_line(tmp_path):
    """`solve --monitor FILE`: one IAGA-2002 file for the passes, instead of pass.toml's."""
    import subprocess
    import sys

    sc = scenario()
    passes, _, _ = simulate(sc, "H-H(5)", seed=7)
    write_pass(passes[0], tmp_path / "enu")
    _field_pass(tmp_path / "enu", tmp_path / "f", (0.0, 0.0, 0.0))
    shutil.move(tmp_path / "f" / "mon.iaga", tmp_path / "observatory.sec")
    toml = (tmp_path / "f" / "pass.toml").read_text()
    (tmp_path / "f" / "pass.toml").write_text(
        toml.replace('[monitor]\nfile = "mon.iaga"\nformat = "iaga2002"\n', "")
    )
    assert read_pass(tmp_path / "f").monitor is None
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "arraycal",
            "solve",
            tmp_path / "f",
            "--out",
            tmp_path / "s",
            "--monitor",
            tmp_path / "observatory.sec",
            "--json",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert "observatory.sec" in (tmp_path / "s" / "solution.json").read_text()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = solve_dirs([tmp_path / "enu"], tmp_path / "ref").sensors[0]
    import json

    got = json.loads(r.stdout)["sensors"][0]["pose_m_deg"]
    np.testing.assert_allclose(got[:3], ref.pose[:3], atol=2e-3)


_PASS_TABLES = {
    "nav": ["file", "format", "attitude", "drop_quality", "current", "geoid_separation_m"],
    "monitor": ["file", "format", "declination_baseline_min"],
    "time": ["origin_utc", "offset_s", "gpst_to_utc"],
    "site": ["lat_deg", "lon_deg", "height_m", "crs", "easting_m", "northing_m"],
}
_ANY = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-100, 100),
    st.booleans(),
    st.sampled_from(
        [
            "rtklib",
            "nmea",
            "EPSG:32632",
            "EPSG:4326",
            "absolute",
            "iaga2002",
            "csv",
            "rover.pos",
            "mon.iaga",
            "attitude.csv",
            "2024-03-01T00:00:00",
            "float",
            "x",
        ]
    ),
    st.lists(st.sampled_from(["float", "single", "fix", 3]), max_size=3),
    st.fixed_dictionaries({}, optional={"nav": st.floats(-30, 30), "x": st.integers()}),
)


@pytest.fixture(scope="module")
def field_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("fieldprop")
    passes, _, _ = simulate(scenario(), "H-H(5)", seed=8)
    write_pass(passes[0], d / "enu")
    _field_pass(d / "enu", d / "f", (0.1, -0.5, -0.2))
    return d / "f"


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    tables=st.fixed_dictionaries(
        {},
        optional={
            name: st.dictionaries(st.sampled_from(keys), _ANY, max_size=3)
            for name, keys in _PASS_TABLES.items()
        },
    )
)
def test_pass_toml_field_tables_are_read_or_refused(field_dir, tmp_path_factory, tables):
    """Random [nav], [monitor], [time] and [site] tables over a valid field pass: the pass is
    read, or refused with an InputError naming a file; never another exception."""
    d = tmp_path_factory.mktemp("case")
    for f in field_dir.iterdir():
        shutil.copy(f, d / f.name)
    head = (field_dir / "pass.toml").read_text().split("[site]")[0]
    noise = (field_dir / "pass.toml").read_text().split("[noise]")[1]
    body = "".join(
        f"[{name}]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in t.items())
        for name, t in tables.items()
    )
    (d / "pass.toml").write_text(head + body + "[noise]" + noise)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            p = read_pass(d)
        assert p.nav.time_s.size > 0
    except InputError as err:
        assert str(d) in str(err) or "[site]" in str(err) or "offset_s" in str(err)
