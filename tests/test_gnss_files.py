# ruff: noqa: E501  (the excerpts keep their programs' own line layouts)
"""Navigation files as other people's software writes them (issue 16): RTKLIB .pos with
whole-second times and its time systems, GPST -> UTC by leap seconds, NMEA 0183 logs, files
closed after reading.

Provenance: the .pos excerpt is written here by hand to the layout of rnx2rtkp (RTKLIB 2.5.0 EX)
with out-timendec = 0; NMEA sentences follow NMEA 0183 (GGA, RMC, ZDA, HDT) and the PASHR layout
as Applanix and Trimble describe it, with checksums computed here; the numbers are made up.
"""

import functools
import operator
import shutil
import subprocess
import sys
import warnings
from datetime import datetime, timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arraycal.errors import InputError
from arraycal.frames import world2body_matrix
from arraycal.geodesy import Site, enu2geodetic
from arraycal.io.csvfile import write_csv
from arraycal.io.leapseconds import LEAP_SECONDS, gpst_minus_utc_s
from arraycal.io.nmea import read_nmea
from arraycal.io.passdir import read_pass, write_layout, write_pass
from arraycal.io.rtklib import read_pos
from arraycal.simulate import simulate

from .conftest import scenario
from .test_iaga_files import _write_hdzf

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")
SITE = Site(54.33, 10.17, 41.5)


# ---------------------------------------------------------------- RTKLIB and leap seconds

# rnx2rtkp (RTKLIB 2.5.0 EX layout) with out-timendec = 0: whole-second times
POS_WHOLE_SECONDS = """\
% program   : RNX2RTKP ver.2.5.0 EX
% inp file  : rover.23o
% inp file  : base.23o
% inp file  : brdc1920.23p
% obs start : 2023/07/11 06:04:32 GPST (week2270 194672.0s)
% obs end   : 2023/07/11 06:04:34 GPST (week2270 194674.0s)
% pos mode  : Kinematic
% freqs     : L1+L2
% solution  : Forward
% elev mask : 15.0 deg
% dynamics  : off
% tidecorr  : off
% ionos opt : Broadcast
% tropo opt : Saastamoinen
% ephemeris : Broadcast
% navi sys  : GPS Galileo BDS
% amb res   : Continuous
% val thres : 3.0
% antenna1  :                       ( 0.0000  0.0000  0.0000)
% ref pos   :  30.529000000  114.356000000    25.0000
%
% (lat/lon/height=WGS84/ellipsoidal,Q=1:fix,2:float,3:sbas,4:dgps,5:single,6:ppp,ns=# of satellites)
%  {system}                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio
2023/07/11 06:04:32   30.529123456  114.356234567    12.3456   1  14   0.0051   0.0042   0.0113   0.0019   0.0008   0.0021   1.00   25.6
2023/07/11 06:04:33   30.529123987  114.356235012    12.3470   1  14   0.0051   0.0042   0.0113   0.0019   0.0008   0.0021   1.00   25.9
2023/07/11 06:04:34   30.529124501  114.356235498    12.3481   2  13   0.0300   0.0250   0.0700   0.0019   0.0008   0.0021   1.00    2.4
"""


@pytest.mark.parametrize(("system", "shift"), [("GPST", 18.0), ("UTC", 0.0), ("JST", 9 * 3600.0)])
def test_rtklib_whole_second_times_and_time_systems(tmp_path, system, shift):
    (tmp_path / "r.pos").write_text(POS_WHOLE_SECONDS.format(system=system))
    origin = datetime(2023, 7, 11, 6)
    written = 272.0 + np.arange(3.0)  # 06:04:32 .. 06:04:34 as written
    t, lat, _, h, q = read_pos(tmp_path / "r.pos", origin)
    np.testing.assert_allclose(t, written)  # as written without to_utc
    info = {}
    t, *_ = read_pos(tmp_path / "r.pos", origin, to_utc=True, info=info)
    np.testing.assert_allclose(t, written - shift)
    assert info["system"] == system and list(q) == [1, 1, 2] and h[2] == pytest.approx(12.3481)


# TAI - UTC from IERS Bulletin C, written out independently of the package's table
TAI_MINUS_UTC = {
    "1981-07-01": 20, "1982-07-01": 21, "1983-07-01": 22, "1985-07-01": 23, "1988-01-01": 24,
    "1990-01-01": 25, "1991-01-01": 26, "1992-07-01": 27, "1993-07-01": 28, "1994-07-01": 29,
    "1996-01-01": 30, "1997-07-01": 31, "1999-01-01": 32, "2006-01-01": 33, "2009-01-01": 34,
    "2012-07-01": 35, "2015-07-01": 36, "2017-01-01": 37,
}  # fmt: skip
TAI_MINUS_GPST = 19


@pytest.mark.parametrize("day", list(TAI_MINUS_UTC))
def test_leap_seconds_at_each_boundary(day):
    """GPST - UTC = (TAI - UTC) - 19 s: the old count up to the leap second (the GPST second
    that UTC writes 23:59:60), refused inside it, the new count from UTC midnight on."""
    new = TAI_MINUS_UTC[day] - TAI_MINUS_GPST
    midnight_utc = datetime.fromisoformat(day)
    at_midnight = midnight_utc + timedelta(seconds=new)  # GPST of 00:00:00 UTC
    assert gpst_minus_utc_s(at_midnight) == new
    assert at_midnight - timedelta(seconds=gpst_minus_utc_s(at_midnight)) == midnight_utc
    assert gpst_minus_utc_s(at_midnight - timedelta(seconds=1, milliseconds=1)) == new - 1
    with pytest.raises(ValueError, match="leap second"):
        gpst_minus_utc_s(at_midnight - timedelta(milliseconds=500))
    assert len(LEAP_SECONDS) == len(TAI_MINUS_UTC)


@pytest.mark.parametrize(
    ("when", "n"),
    [
        ("2006-06-01", 14),
        ("2010-06-01", 15),
        ("2014-06-01", 16),
        ("2016-06-01", 17),
        ("2024-03-01", 18),
    ],
)
def test_leap_seconds_between_boundaries(when, n):
    assert gpst_minus_utc_s(datetime.fromisoformat(when)) == n


def test_dates_after_the_known_table_warn():
    from arraycal.io.leapseconds import KNOWN_THROUGH, gpst_to_utc

    late = datetime(KNOWN_THROUGH.year + 1, 3, 1)
    with pytest.warns(UserWarning, match="leap-second table"):
        (utc,) = gpst_to_utc([late])
    assert late - utc == timedelta(seconds=18)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        gpst_to_utc([datetime(2024, 3, 1)])


def test_pos_across_a_leap_second_is_refused_naming_the_line(tmp_path):
    lines = POS_WHOLE_SECONDS.format(system="GPST").splitlines()[:-3]
    for s in ("2017/01/01 00:00:16", "2017/01/01 00:00:17", "2017/01/01 00:00:18"):
        lines.append(
            f"{s}   30.529123456  114.356234567    12.3456   1  14" + " 0.0051" * 6 + " 1.00 25.6"
        )
    (tmp_path / "leap.pos").write_text("\n".join(lines) + "\n")
    with pytest.raises(InputError, match="leap second") as err:
        read_pos(tmp_path / "leap.pos", datetime(2016, 12, 31), to_utc=True)
    assert f"leap.pos:{len(lines) - 1}" in str(err.value) or "line" in str(err.value)


def test_pos_heights_above_the_geoid_are_found_in_the_header(tmp_path):
    # rtkpost with out-height = geodetic says so in its header; read as ellipsoidal, the
    # coil came out 40 m deep and every sensor with it, status ok
    text = POS_WHOLE_SECONDS.format(system="GPST")
    (tmp_path / "ell.pos").write_text(text)
    (tmp_path / "geo.pos").write_text(text.replace("WGS84/ellipsoidal", "WGS84/geodetic"))
    origin = datetime(2023, 7, 11, 6)
    info = {}
    read_pos(tmp_path / "ell.pos", origin, info=info)
    assert info["geoid_line"] is None
    read_pos(tmp_path / "geo.pos", origin, info=info)
    assert info["geoid_line"] == 22  # the header line that says so


def test_pos_files_of_two_runs_joined_are_read_whole(tmp_path):
    # only the rows after the last header were read: half the pass dropped without a word
    first = POS_WHOLE_SECONDS.format(system="GPST")
    second = first.replace("06:04:3", "06:05:3")
    (tmp_path / "joined.pos").write_text(first + second)
    t, *_ = read_pos(tmp_path / "joined.pos", datetime(2023, 7, 11, 6))
    np.testing.assert_allclose(t, [272, 273, 274, 332, 333, 334])
    geodetic = second.replace("WGS84/ellipsoidal", "WGS84/geodetic")  # the same columns
    (tmp_path / "heights.pos").write_text(first + geodetic)
    with pytest.raises(InputError, match="line 48: this header's heights are WGS84/geodetic"):
        read_pos(tmp_path / "heights.pos", datetime(2023, 7, 11, 6))
    other = second.replace("  Q  ns", "  Q  ns  vn(m/s)")
    (tmp_path / "mixed.pos").write_text(first + other)
    with pytest.raises(InputError, match="line 49: this header names other columns than line 23"):
        read_pos(tmp_path / "mixed.pos", datetime(2023, 7, 11, 6))


def test_a_pos_last_line_cut_is_left_out_with_a_warning(tmp_path):
    # as a CSV logger's: a .pos copied while rtkpost still writes it
    text = POS_WHOLE_SECONDS.format(system="GPST")
    (tmp_path / "cut.pos").write_text(text[:-40])
    with pytest.warns(
        UserWarning, match="line 26: the last line has no line end and only 10 fields"
    ):
        t, *_ = read_pos(tmp_path / "cut.pos", datetime(2023, 7, 11, 6))
    np.testing.assert_allclose(t, [272, 273])
    (tmp_path / "short.pos").write_text(text[:-40] + "\n")  # with its line end: refused
    with pytest.raises(InputError, match="line 26: 10 fields, expected 15"):
        read_pos(tmp_path / "short.pos", datetime(2023, 7, 11, 6))


def test_pos_times_after_the_known_table_warn(tmp_path):
    from arraycal.io.leapseconds import KNOWN_THROUGH

    year = f"{KNOWN_THROUGH.year + 1}/07/11"
    (tmp_path / "late.pos").write_text(
        POS_WHOLE_SECONDS.format(system="GPST").replace("2023/07/11", year)
    )
    origin = datetime(KNOWN_THROUGH.year + 1, 7, 11, 6)
    with pytest.warns(UserWarning, match="leap-second table"):
        read_pos(tmp_path / "late.pos", origin, to_utc=True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        read_pos(tmp_path / "late.pos", origin)  # as written: no table used


def test_origin_utc_with_an_offset_or_as_a_toml_date_time():
    # "+02:00" and TOML's own date-time (aware, Z) ended in a TypeError (naive - aware)
    import tomllib

    from arraycal.io.iaga import parse_utc

    given = ["2023-07-11T06:00:00", "2023-07-11T06:00:00Z", "2023-07-11T08:00:00+02:00"]
    given += [
        tomllib.loads(f"t = {v}")["t"] for v in ("2023-07-11T06:00:00Z", "2023-07-11T06:00:00")
    ]
    for v in given:
        assert parse_utc(v) == datetime(2023, 7, 11, 6), v
        assert parse_utc(v).tzinfo is None


# ---------------------------------------------------------------- files are closed


def test_readers_close_their_files(tmp_path):
    """With ResourceWarning as an error (and -X dev), reading IAGA-2002, .pos and NMEA files
    leaves no 'unclosed file' behind."""
    _write_hdzf(tmp_path / "bou.min")
    (tmp_path / "r.pos").write_text(POS_WHOLE_SECONDS.format(system="GPST"))
    (tmp_path / "n.nmea").write_text(
        _nmea("GPGGA,060432.00,3031.7474074,N,11421.3740740,E,4,14,0.7,10.0,M,2.3,M,1.0,0000")
        + "\n"
    )
    code = (
        "import gc, datetime as d\n"
        "from arraycal.io.iaga import read_iaga2002\n"
        "from arraycal.io.rtklib import read_pos\n"
        "from arraycal.io.nmea import read_nmea\n"
        f"o = d.datetime(2023, 7, 11)\n"
        f"read_iaga2002({str(tmp_path / 'bou.min')!r}, o)\n"
        f"read_pos({str(tmp_path / 'r.pos')!r}, o)\n"
        f"read_nmea({str(tmp_path / 'n.nmea')!r}, o)\n"
        "gc.collect()\n"
    )
    r = subprocess.run(
        [sys.executable, "-X", "dev", "-W", "error::ResourceWarning", "-c", code],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    assert "unclosed" not in r.stderr and "ResourceWarning" not in r.stderr, r.stderr


# ---------------------------------------------------------------- NMEA 0183


def _nmea(body):
    """A sentence with its checksum: XOR of the bytes between '$' and '*', two hex digits."""
    return f"${body}*{functools.reduce(operator.xor, body.encode(), 0):02X}"


def _ddmm(value, width):
    deg = int(abs(value))
    return f"{deg:0{width}d}{(abs(value) - deg) * 60:010.7f}"


def _gga(when, lat, lon, h_ell, sep=40.1234, qual=4):
    return _nmea(
        f"GPGGA,{when:%H%M%S}.{when.microsecond // 1000:03d},{_ddmm(lat, 2)},{'N' if lat >= 0 else 'S'},"
        f"{_ddmm(lon, 3)},{'E' if lon >= 0 else 'W'},{qual},14,0.7,{h_ell - sep:.4f},M,{sep:.4f},M,1.0,0000"
    )


def _pashr(when, heading, roll, pitch):
    return _nmea(
        f"PASHR,{when:%H%M%S}.{when.microsecond // 1000:03d},{heading % 360:.5f},T,{roll:+.5f},{pitch:+.5f},0.01,0.020,0.020,0.050,1,1"
    )


@pytest.mark.parametrize("decimals", [0, 1, 2, 3])
def test_pashr_times_of_any_decimals_are_read(tmp_path, decimals):
    # pynmea2 takes a PASHR for an attitude only with 2-3 decimals: the others were dropped
    # uncounted, and the log said to have no PASHR sentences
    when = datetime(2024, 3, 1, 10, 0, 0)
    lines = []
    for k in range(3):
        t = when + timedelta(seconds=k + 0.5 * (decimals > 0))
        stamp = f"{t:%H%M%S}" + (f"{t.microsecond / 1e6:.{decimals}f}"[1:] if decimals else "")
        lines += [
            _gga(t, 54.33, 10.17, 41.5),
            _nmea(f"PASHR,{stamp},{90 + k:.2f},T,+1.50,-0.75,0.01,0.020,0.020,0.050,1,1"),
        ]
    (tmp_path / "a.nmea").write_text("\n".join(lines) + "\n")
    log = read_nmea(tmp_path / "a.nmea", when)
    np.testing.assert_allclose(log.attitude_time_s, np.arange(3) + 0.5 * (decimals > 0))
    np.testing.assert_allclose(log.roll_deg, 1.5)
    np.testing.assert_allclose(log.pitch_deg, -0.75)
    np.testing.assert_allclose(log.heading_deg, [90, 91, 92])


def test_a_gga_whose_time_cannot_be_read_is_counted(tmp_path):
    # pynmea2 hands back "235960.00" as text: the fix was dropped without a word
    when = datetime(2024, 3, 1, 10)
    good = [_gga(when, 54.33, 10.17, 41.5), _gga(when + timedelta(seconds=1), 54.33, 10.17, 41.5)]
    bad = _gga(when, 54.33, 10.17, 41.5).split(",")
    bad[1] = "235960.00"
    bad = _nmea(",".join(bad)[1:].split("*")[0])
    adu = _nmea("PASHR,ATT,360000.0,90.0,-0.5,1.2,0.0,0.0,0")  # Ashtech ADU's: not ours, ignored
    (tmp_path / "g.nmea").write_text("\n".join([good[0], bad, adu, good[1]]) + "\n")
    with pytest.warns(UserWarning, match="1 lines are not valid NMEA sentences .* on line 2"):
        log = read_nmea(tmp_path / "g.nmea", when)
    np.testing.assert_allclose(log.time_s, [0.0, 1.0])


def test_nmea_log_across_midnight(tmp_path):
    """GGA, RMC, HDT and PASHR at 5 Hz over midnight (RMC dates the log); a line with a bad
    checksum and a logger's time-stamp prefix."""
    start = datetime(2024, 2, 29, 23, 59, 59)
    log = [_nmea("GPRMC,235959.00,A,5419.8000000,N,01010.2000000,E,4.1,90.0,290224,,,R")]
    for k in range(10):
        when = start + timedelta(seconds=0.2 * k)
        log += [
            "2024-02-29T23:59:59.9 " + _gga(when, 54.33 + 1e-6 * k, 10.17, 41.5 + 0.01 * k),
            _nmea(f"HEHDT,{100.0 + k:.3f},T"),
            _pashr(when, 99.0, 1.0 + 0.1 * k, -0.5),
        ]
    log.insert(5, log[4][:-2] + "00")  # a corrupted copy of a sentence: left out
    (tmp_path / "n.nmea").write_text("\n".join(log) + "\n")
    origin = datetime(2024, 2, 29, 23, 0)
    with pytest.warns(UserWarning, match="1 lines are not valid NMEA"):
        nav = read_nmea(tmp_path / "n.nmea", origin)
    np.testing.assert_allclose(nav.time_s, 3599.0 + 0.2 * np.arange(10), atol=1e-5)
    np.testing.assert_allclose(nav.height_m, 41.5 + 0.01 * np.arange(10), atol=1e-9)
    np.testing.assert_allclose(nav.lat_deg, 54.33 + 1e-6 * np.arange(10), atol=1e-9)
    assert set(nav.quality) == {"fix"}
    np.testing.assert_allclose(nav.heading_deg, 100.0 + np.arange(10))  # HDT at each burst
    np.testing.assert_allclose(nav.heading_time_s, nav.time_s)
    np.testing.assert_allclose(nav.roll_deg, 1.0 + 0.1 * np.arange(10), atol=1e-9)


def test_nmea_date_from_the_origin_when_no_sentence_dates(tmp_path):
    when = datetime(2024, 3, 1, 0, 0, 30)
    (tmp_path / "n.nmea").write_text(
        "\n".join(
            [_gga(when, 54.33, 10.17, 41.5), _gga(when + timedelta(seconds=1), 54.33, 10.17, 41.5)]
        )
    )
    nav = read_nmea(tmp_path / "n.nmea", datetime(2024, 2, 29, 23, 59))  # origin the day before
    np.testing.assert_allclose(nav.time_s, [90.0, 91.0])


def test_nmea_refusals(tmp_path):
    when = datetime(2024, 3, 1, 10)
    no_sep = _nmea("GPGGA,100000.00,5419.8000000,N,01010.2000000,E,4,14,0.7,1.4,M,,M,1.0,0000")
    (tmp_path / "a.nmea").write_text(no_sep + "\n")
    with pytest.raises(InputError, match="geoid_separation_m") as err:
        read_nmea(tmp_path / "a.nmea", when)
    assert "a.nmea:1" in str(err.value) or "line 1" in str(err.value)
    nav = read_nmea(tmp_path / "a.nmea", when, geoid_separation_m=40.1)
    assert nav.height_m[0] == pytest.approx(41.5)
    (tmp_path / "b.nmea").write_text("hello\n$GPGSV,1,1,00*79\n")
    with pytest.warns(UserWarning):
        with pytest.raises(InputError, match="not an NMEA navigation log"):
            read_nmea(tmp_path / "b.nmea", when)
    back = [_gga(when + timedelta(seconds=1), 54.33, 10.17, 41.5), _gga(when, 54.33, 10.17, 41.5)]
    (tmp_path / "c.nmea").write_text("\n".join(back) + "\n")
    with pytest.raises(InputError, match="does not increase"):
        read_nmea(tmp_path / "c.nmea", when)


@pytest.fixture(scope="module")
def enu_pass(tmp_path_factory):
    d = tmp_path_factory.mktemp("realfiles")
    passes, _, layout = simulate(scenario(), "H-H(5)", seed=11)
    write_pass(passes[0], d / "enu")
    write_layout(layout, d / "layout.csv")
    return d


def _nmea_pass(src, dst, lever, midnight_at_s=100.0):
    """The ENU pass ``src`` as an NMEA log (GGA of the antenna, HDT, PASHR) crossing midnight
    ``midnight_at_s`` into the pass, with the coil current in current.csv."""
    p = read_pass(src)
    dst.mkdir(parents=True)
    shutil.copy(src / "sensors.csv", dst / "sensors.csv")
    shutil.copy(src / "monitor.csv", dst / "monitor.csv")
    att = p.nav.pose[:, 3:]
    c_gb = world2body_matrix(att[:, 0], att[:, 1], att[:, 2])
    antenna = p.nav.pose[:, :3] - np.einsum("nji,j->ni", c_gb, np.asarray(lever))
    lat, lon, h = enu2geodetic(SITE, antenna[:, 0], antenna[:, 1], antenna[:, 2])
    origin = datetime(2024, 3, 1) - timedelta(seconds=midnight_at_s)
    deg = np.degrees(att)
    log = [_nmea("GNZDA,235800.00,29,02,2024,00,00")]
    for k, t in enumerate(p.nav.time_s):
        when = origin + timedelta(milliseconds=round(t * 1000))
        log += [
            _gga(when, lat[k], lon[k], h[k]),
            _nmea(f"GPHDT,{deg[k, 0] % 360:.5f},T"),
            _pashr(when, deg[k, 0] + 0.5, deg[k, 2], deg[k, 1]),  # PASHR's own heading unused
        ]
    (dst / "nav.nmea").write_text("\r\n".join(log) + "\r\n")
    write_csv(dst / "current.csv", {"time_s": p.nav.time_s, "current_A": p.nav.current_A})
    noise = "\n".join(f"{k} = {v!r}" for k, v in p.noise.to_table().items())
    (dst / "pass.toml").write_text(
        f"""format = "arraycal-pass/1"
[coil]
side_x_m = {p.coil.side_x_m}
side_y_m = {p.coil.side_y_m}
turns = {p.coil.turns}
lever_arm_m = {list(map(float, lever))}
[timing]
sensor_lag_s = {p.sensor_lag_s}
[site]
lat_deg = {SITE.lat_deg}
lon_deg = {SITE.lon_deg}
height_m = {SITE.height_m}
[nav]
file = "nav.nmea"
format = "nmea"
current = "current.csv"
[time]
origin_utc = "{origin.isoformat()}"
[noise]
{noise}
"""
    )
    return p


def test_nmea_pass_matches_the_enu_pass(enu_pass, tmp_path):
    """The same pass as an NMEA log over midnight with a lever arm: the navigation read back
    equals the ENU pass's (positions to the log's resolution, attitude to 1e-4 deg)."""
    lever = (0.3, -1.4, -0.5)
    p = _nmea_pass(enu_pass / "enu", tmp_path / "n", lever)
    q = read_pass(tmp_path / "n")
    np.testing.assert_allclose(q.nav.time_s, p.nav.time_s, atol=1e-5)
    np.testing.assert_allclose(q.nav.pose[:, :3], p.nav.pose[:, :3], atol=2e-3)
    np.testing.assert_allclose(
        np.degrees(q.nav.pose[:, 3:]), np.degrees(np.unwrap(p.nav.pose[:, 3:], axis=0)), atol=1e-4
    )
    np.testing.assert_array_equal(q.nav.current_A, p.nav.current_A)
    # the attitude log instead of the log's PASHR/HDT (and of current.csv): the same navigation
    deg = np.degrees(p.nav.pose[:, 3:])
    write_csv(
        tmp_path / "n" / "attitude.csv",
        {"time_s": p.nav.time_s, "heading_deg": deg[:, 0], "pitch_deg": deg[:, 1],
         "roll_deg": deg[:, 2], "current_A": p.nav.current_A},
    )  # fmt: skip
    toml = (tmp_path / "n" / "pass.toml").read_text()
    (tmp_path / "n" / "pass.toml").write_text(
        toml.replace('current = "current.csv"', 'attitude = "attitude.csv"')
    )
    r = read_pass(tmp_path / "n")
    np.testing.assert_allclose(r.nav.pose, q.nav.pose, atol=2e-6)
    np.testing.assert_array_equal(r.nav.current_A, p.nav.current_A)


def test_solve_from_an_nmea_pass_matches_the_enu_solve(enu_pass, tmp_path):
    from arraycal.api import solve_dirs

    _nmea_pass(enu_pass / "enu", tmp_path / "n", (0.2, -1.0, -0.5))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = solve_dirs([enu_pass / "enu"], tmp_path / "sa")
        b = solve_dirs([tmp_path / "n"], tmp_path / "sb")
    assert a.sensors and len(a.sensors) == len(b.sensors)
    for sa, sb in zip(a.sensors, b.sensors):
        np.testing.assert_allclose(sb.pose[:3], sa.pose[:3], atol=2e-3)
        np.testing.assert_allclose(np.degrees(sb.pose[3:]), np.degrees(sa.pose[3:]), atol=5e-3)


def test_nmea_pass_errors(enu_pass, tmp_path):
    _nmea_pass(enu_pass / "enu", tmp_path / "f", (0.0, 0.0, 0.0))
    toml = (tmp_path / "f" / "pass.toml").read_text()
    cases = {
        "no current": (toml.replace('current = "current.csv"\n', ""), "coil current"),
        "no site": (toml.replace("[site]\n", "[other]\n"), r"needs \[site\]"),
        "bad drop": (
            toml.replace('format = "nmea"', 'format = "nmea"\ndrop_quality = ["x"]'),
            "unknown",
        ),
        "no origin": (toml.replace("origin_utc", "origin_x"), "origin_utc"),
        # the sea surface's height given as the ellipsoid's (or heights above the geoid)
        "coil off the surface": (
            toml.replace("height_m = 41.5", "height_m = 0.0"),
            r"the coil is 41\.\d m above the site's \[site\] height_m",
        ),
    }
    for name, (text, expect) in cases.items():
        d = tmp_path / name.replace(" ", "_")
        shutil.copytree(tmp_path / "f", d)
        (d / "pass.toml").write_text(text)
        with pytest.raises(InputError, match=expect):
            read_pass(d)
    d = tmp_path / "no_pashr"
    shutil.copytree(tmp_path / "f", d)
    text = (d / "nav.nmea").read_text()
    (d / "nav.nmea").write_text("".join(ln for ln in text.splitlines(True) if "PASHR" not in ln))
    with pytest.raises(InputError, match="no roll and pitch"):
        read_pass(d)


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=st.data())
def test_broken_nmea_logs_are_read_or_refused(tmp_path, data):
    when = datetime(2024, 3, 1, 10)
    lines = [_nmea("GPRMC,100000.00,A,5419.8000000,N,01010.2000000,E,4.1,90.0,010324,,,R")]
    for k in range(4):
        w = when + timedelta(seconds=k)
        lines += [_gga(w, 54.33, 10.17, 41.5), _nmea("GPHDT,90.0,T"), _pashr(w, 90.0, 1.0, 0.5)]
    k = data.draw(st.integers(0, len(lines) - 1))
    how = data.draw(st.sampled_from(["drop", "cut", "garbage", "swap", "dup"]))
    if how == "drop":
        del lines[k]
    elif how == "cut":
        lines[k] = lines[k][: data.draw(st.integers(0, len(lines[k])))]
    elif how == "garbage":
        lines[k] = data.draw(st.text(max_size=60))
    elif how == "swap" and k + 1 < len(lines):
        lines[k], lines[k + 1] = lines[k + 1], lines[k]
    elif how == "dup":
        lines.insert(k, lines[k])
    path = tmp_path / "x.nmea"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8", errors="replace")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            nav = read_nmea(path, when)
        assert np.all(np.diff(nav.time_s) > 0) and np.all(np.diff(nav.attitude_time_s) > 0)
    except InputError as err:
        assert str(path) in str(err)
