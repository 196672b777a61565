# ruff: noqa: E501  (the excerpts keep their programs' own line layouts)
"""Files as other people's software writes them (issue 16): USGS IAGA-2002 variation data with
DECBAS (HDZF minute, HEZF second), interval-type time stamps, RTKLIB .pos with whole-second
times, GPST -> UTC by leap seconds, NMEA 0183 logs, projected (UTM) coordinates.

Provenance of the excerpts: each is written here by hand to the layout of the program named
beside it (header records, column order and widths); the numbers are made up for the tests.
"""

import functools
import operator
import shutil
import subprocess
import sys
import warnings
from datetime import datetime, timedelta

import numpy as np
import pyproj
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from arraycal.errors import InputError
from arraycal.frames import world2body_matrix
from arraycal.geodesy import (
    Site,
    enu2geodetic,
    geodetic2enu,
    geodetic2projected,
    grid_convergence_deg,
)
from arraycal.io.csvfile import write_csv
from arraycal.io.iaga import read_iaga2002, write_iaga2002
from arraycal.io.leapseconds import LEAP_SECONDS, gpst_minus_utc_s
from arraycal.io.nmea import read_nmea
from arraycal.io.passdir import read_layout, read_pass, write_layout, write_pass
from arraycal.io.rtklib import read_pos
from arraycal.io.streams import read_nav
from arraycal.simulate import simulate

from .conftest import ROOT, scenario

pytestmark = pytest.mark.filterwarnings("ignore:some shared parameters")
SITE = Site(54.33, 10.17, 41.5)
UTM32 = "EPSG:32632"  # WGS 84 / UTM zone 32N: central meridian 9 E, so SITE is 1.17 deg east


# ---------------------------------------------------------------- IAGA-2002 as USGS writes it


def _usgs_header(reported, interval, data_type="variation", decbas=5527, code="BOU"):
    """Header records in the layout of USGS Geomagnetism Program IAGA-2002 files (as its
    geomag-algorithms writer produces them for BOU): 12 records, then the DECBAS comment."""
    rec = [
        ("Format", "IAGA-2002"),
        ("Source of Data", "United States Geological Survey (USGS)"),
        ("Station Name", "Boulder"),
        ("IAGA CODE", code),
        ("Geodetic Latitude", "40.137"),
        ("Geodetic Longitude", "254.763"),
        ("Elevation", "1682"),
        ("Reported", reported),
        ("Sensor Orientation", reported),
        ("Digital Sampling", "0.01 second"),
        ("Data Interval Type", interval),
        ("Data Type", data_type),
    ]
    out = [f" {k:<23}{v:<44}|" for k, v in rec]
    if decbas is not None:
        out += [
            f" # DECBAS               {decbas:<8d}(Baseline declination value in       |",
            " #                      tenths of minutes East (0-216,000)).         |",
        ]
    out += [
        " # Vector 1-minute values are computed from 1-second values using    |",
        " # the INTERMAGNET gaussian filter centered on the minute.           |",
    ]
    return out


def _records(stamps, rows, code, reported):
    head = "DATE       TIME         DOY     " + "".join(f"{code}{c:<7}" for c in reported) + "|"
    body = [
        f"{t:%Y-%m-%d %H:%M:%S}.000 {t.timetuple().tm_yday:03d}    "
        + "".join(f"{v:10.2f}" for v in row)
        for t, row in zip(stamps, rows)
    ]
    return [head] + body


T0 = datetime(2023, 7, 11, 6, 0)
H_OBS = np.array([20830.12, 20830.40, 20829.87])  # along the DECBAS meridian
D_OBS = np.array([-1.53, -1.61, -1.48])  # minutes of arc from it
Z_OBS = np.array([47293.06, 47293.31, 47292.90])


def _geomagio_xy(h, e, decbas_tenths):
    """X, Y from observatory h, e as USGS's geomag-algorithms defines them: magnetic H =
    hypot(h, e), D = D0 + atan2(e, h), X = H cos D, Y = H sin D (an independent route)."""
    d = np.radians(decbas_tenths / 600.0) + np.arctan2(e, h)
    mag_h = np.hypot(h, e)
    return mag_h * np.cos(d), mag_h * np.sin(d)


def _write_hdzf(path, decbas=5527, data_type="variation", interval=None):
    interval = interval or "filtered 1-minute (00:15-01:45)"
    stamps = [T0 + timedelta(minutes=k) for k in range(3)]
    rows = np.column_stack([H_OBS, D_OBS, Z_OBS, np.full(3, 52018.0)])
    lines = _usgs_header("HDZF", interval, data_type, decbas) + _records(
        stamps, rows, "BOU", "HDZF"
    )
    path.write_text("\n".join(lines) + "\n")
    return path


def test_usgs_variation_hdzf_is_turned_by_decbas(tmp_path):
    """D of a USGS variation file is from the DECBAS meridian (552.7'): the field's east and
    north come out turned by 9.2 deg from what D alone says, matching geomag-algorithms."""
    info = {}
    t, b = read_iaga2002(_write_hdzf(tmp_path / "bou.min"), T0, info=info)
    np.testing.assert_allclose(t, [0.0, 60.0, 120.0])  # filter centred on the minute
    x, y = _geomagio_xy(H_OBS, H_OBS * np.tan(np.radians(D_OBS / 60)), 5527)
    np.testing.assert_allclose(b[:, 1], x, atol=1e-6)
    np.testing.assert_allclose(b[:, 0], y, atol=1e-6)
    np.testing.assert_allclose(b[:, 2], -Z_OBS)
    dec = np.degrees(np.arctan2(b[:, 0], b[:, 1]))
    np.testing.assert_allclose(dec, (552.7 + D_OBS) / 60.0, atol=1e-9)
    assert info["baseline_min"] == pytest.approx(552.7) and info["data_type"] == "variation"


def test_variation_d_without_a_baseline_is_refused_or_declared(tmp_path):
    path = _write_hdzf(tmp_path / "nodecbas.min", decbas=None)
    with pytest.raises(InputError, match="DECBAS") as err:
        read_iaga2002(path, T0)
    assert str(path) in str(err.value) and "declination_baseline_min" in str(err.value)
    # declared in pass.toml instead: the same field as with the comment
    _, declared = read_iaga2002(path, T0, baseline_min=552.7)
    _, from_file = read_iaga2002(_write_hdzf(tmp_path / "bou.min"), T0)
    np.testing.assert_allclose(declared, from_file, atol=1e-9)
    # "absolute": D is the full declination, H the horizontal intensity
    _, absolute = read_iaga2002(path, T0, baseline_min="absolute")
    d = np.radians(D_OBS / 60)
    np.testing.assert_allclose(
        absolute[:, :2], np.column_stack([H_OBS * np.sin(d), H_OBS * np.cos(d)])
    )
    # a declaration that contradicts the file's comment is refused
    with pytest.raises(InputError, match="DECBAS 5527"):
        read_iaga2002(tmp_path / "bou.min", T0, baseline_min=500.0)
    with pytest.raises(InputError, match="minutes of arc"):
        read_iaga2002(path, T0, baseline_min=[1])


def test_definitive_hdzf_keeps_d_absolute(tmp_path):
    """DECBAS applies to variation data; a definitive file's D is the declination itself."""
    _, b = read_iaga2002(_write_hdzf(tmp_path / "d.min", data_type="definitive"), T0)
    d = np.radians(D_OBS / 60)
    np.testing.assert_allclose(b[:, 1], H_OBS * np.cos(d))


def test_usgs_one_second_hezf(tmp_path):
    """HEZF, as USGS publishes one-second variation data: H along the DECBAS meridian, E
    across it (nT)."""
    e_obs = np.array([-9.31, -9.12, -9.48])
    stamps = [T0 + timedelta(seconds=k) for k in range(3)]
    rows = np.column_stack([H_OBS, e_obs, Z_OBS, np.full(3, 88888.0)])
    lines = _usgs_header("HEZF", "Average 1-Second") + _records(stamps, rows, "BOU", "HEZF")
    (tmp_path / "bou.sec").write_text("\n".join(lines) + "\n")
    t, b = read_iaga2002(tmp_path / "bou.sec", T0)
    np.testing.assert_allclose(t, [0.0, 1.0, 2.0])  # no window: at the stamps
    x, y = _geomagio_xy(H_OBS, e_obs, 5527)
    np.testing.assert_allclose(b[:, 1], x, atol=1e-6)
    np.testing.assert_allclose(b[:, 0], y, atol=1e-6)
    # without the comment there is no meridian to refer E to
    nodec = _usgs_header("HEZF", "Average 1-Second", decbas=None)
    (tmp_path / "nodec.sec").write_text(
        "\n".join(nodec + _records(stamps, rows, "BOU", "HEZF")) + "\n"
    )
    with pytest.raises(InputError, match="HEZ data give E"):
        read_iaga2002(tmp_path / "nodec.sec", T0)


@pytest.mark.parametrize("elements", ["HDZ", "HEZ"])
def test_observatory_frame_write_read_round_trip(tmp_path, elements):
    t = np.arange(0.0, 10.0)
    rng = np.random.default_rng(1)
    b = np.array([3400.0, 20500.0, -47000.0]) + rng.normal(0, 3, (t.size, 3))
    write_iaga2002(tmp_path / "m.sec", t, b, T0, elements=elements, decbas=5527)
    assert "# DECBAS" in (tmp_path / "m.sec").read_text()
    _, back = read_iaga2002(tmp_path / "m.sec", T0)
    # D is written to 0.01 minute of arc: 0.06 nT across 20500 nT
    np.testing.assert_allclose(back, b, atol=0.1 if elements == "HDZ" else 0.02)


@pytest.mark.parametrize(
    ("interval", "stamp_min", "shift_s"),
    [
        ("filtered 1-minute (00:15-01:45)", 0, 0.0),  # INTERMAGNET gaussian, centred
        ("Filtered 1-minute (00:30 - 01:29)", 0, 0.0),  # IAGA-2002 sample header, centred
        ("average 1-minute (00:00-00:59)", 0, 30.0),  # start-of-interval mean
        ("1-minute", 0, 0.0),  # no window: as stamped
        ("1-hour (00-59)", 0, 1800.0),  # hourly mean stamped at the hour's start
        ("1-hour (00-59)", 30, 0.0),  # ... or already at half past
    ],
)
def test_interval_values_are_placed_where_the_header_says(tmp_path, interval, stamp_min, shift_s):
    hourly = "hour" in interval
    step = timedelta(hours=1) if hourly else timedelta(minutes=1)
    stamps = [T0 + timedelta(minutes=stamp_min) + k * step for k in range(3)]
    rows = [[20000.0, 3000.0, 47000.0, 51000.0]] * 3
    lines = _usgs_header("XYZF", interval) + _records(stamps, rows, "BOU", "XYZF")
    (tmp_path / "x.iaga").write_text("\n".join(lines) + "\n")
    info = {}
    t, _ = read_iaga2002(tmp_path / "x.iaga", T0, info=info)
    expect = [(s - T0).total_seconds() + shift_s for s in stamps]
    np.testing.assert_allclose(t, expect)
    assert info["shift_s"] == [shift_s]


def test_unreadable_interval_window_warns_and_keeps_stamps(tmp_path):
    lines = _usgs_header("XYZF", "1-minute (from 15 to 45)") + _records(
        [T0], [[20000.0, 3000.0, 47000.0, 51000.0]], "BOU", "XYZF"
    )
    (tmp_path / "x.iaga").write_text("\n".join(lines) + "\n")
    with pytest.warns(UserWarning, match="window not understood"):
        t, _ = read_iaga2002(tmp_path / "x.iaga", T0)
    assert t[0] == 0.0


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


@pytest.fixture(scope="module")
def enu_pass(tmp_path_factory):
    d = tmp_path_factory.mktemp("realfiles")
    passes, _, layout = simulate(scenario(), "H-H(5)", seed=11)
    write_pass(passes[0], d / "enu")
    write_layout(layout, d / "layout.csv")
    return d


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


# ---------------------------------------------------------------- projected coordinates


@settings(max_examples=80, deadline=None)
@given(
    zone=st.integers(1, 60),
    north=st.booleans(),
    dlon=st.floats(-3.0, 3.0),
    lat=st.floats(0.5, 80.0),
)
def test_grid_convergence_matches_pyproj_factors(zone, north, dlon, lat):
    crs = f"EPSG:{32600 + zone if north else 32700 + zone}"
    lat = lat if north else -lat
    lon = -183.0 + 6.0 * zone + dlon
    ref = pyproj.Proj(crs).get_factors(lon, lat).meridian_convergence
    assert grid_convergence_deg(crs, lat, lon) == pytest.approx(ref, abs=2e-5)


def test_convergence_sign_east_of_the_central_meridian():
    """UTM 50N (central meridian 117 E) at 30 N, 120 E: grid north lies 1.5 deg east of true
    north (about 3 deg x sin 30); west of the meridian, as much to the west."""
    assert grid_convergence_deg("EPSG:32650", 30.0, 120.0) == pytest.approx(1.501, abs=1e-3)
    assert grid_convergence_deg("EPSG:32650", 30.0, 114.0) == pytest.approx(-1.501, abs=1e-3)


def test_site_crs_in_pass_and_plan_tables():
    e, n = geodetic2projected(UTM32, SITE.lat_deg, SITE.lon_deg)
    site = Site.from_table(
        {"crs": UTM32, "easting_m": float(e), "northing_m": float(n), "height_m": 41.5}
    )
    assert site.lat_deg == pytest.approx(SITE.lat_deg, abs=1e-9) and site.crs == UTM32
    for bad, why in (
        ("EPSG:4326", "not projected"),
        ("EPSG:99999999", "not a CRS"),
        (5, "CRS name"),
    ):
        with pytest.raises(InputError, match=why):
            Site.from_table({"crs": bad, "lat_deg": 54.0, "lon_deg": 10.0}, "pass.toml")


def _utm_layout(layout, path):
    """``layout`` written in UTM 32N: easting/northing/depth (below the sea surface, the site's
    height) and, where known, headings from grid north: grid = true - convergence, the
    convergence from pyproj's own factors."""
    lat, lon, h = enu2geodetic(SITE, *layout.pose[:, :3].T)
    e, n = geodetic2projected(UTM32, lat, lon)
    conv = np.array(
        [pyproj.Proj(UTM32).get_factors(b, a).meridian_convergence for a, b in zip(lat, lon)]
    )
    cols = {
        "sensor_id": np.array(layout.ids, dtype=object),
        "easting_m": e,
        "northing_m": n,
        "depth_m": SITE.height_m - h,
    }
    if np.all(np.isfinite(layout.pose[:, 3:])):
        cols["grid_heading_deg"] = np.degrees(layout.pose[:, 3]) - conv
        cols["pitch_deg"] = np.degrees(layout.pose[:, 4])
        cols["roll_deg"] = np.degrees(layout.pose[:, 5])
    write_csv(path, cols)
    return conv


def test_layout_in_utm_with_grid_headings(tmp_path):
    rng = np.random.default_rng(3)
    k = 12
    from arraycal.data import Layout

    pose = np.column_stack(
        [rng.uniform(-3000, 3000, k), rng.uniform(-3000, 3000, k), -rng.uniform(5, 60, k),
         rng.uniform(-np.pi, np.pi, k), rng.normal(0, 0.05, k), rng.normal(0, 0.05, k)]
    )  # fmt: skip
    truth = Layout([f"S{i}" for i in range(k)], pose, np.full((k, 2), np.nan))
    conv = _utm_layout(truth, tmp_path / "utm.csv")
    assert np.all(np.abs(conv) > 0.8)  # a real rotation to get right
    site = Site(SITE.lat_deg, SITE.lon_deg, SITE.height_m, UTM32)
    got = read_layout(tmp_path / "utm.csv", site)
    np.testing.assert_allclose(got.pose[:, :3], pose[:, :3], atol=2e-3)
    np.testing.assert_allclose(got.pose[:, 3:], pose[:, 3:], atol=1e-8)
    with pytest.raises(InputError, match="names no crs"):
        read_layout(tmp_path / "utm.csv", SITE)


def test_nav_csv_in_utm_with_grid_headings(enu_pass, tmp_path):
    p = read_pass(enu_pass / "enu")
    pose = p.nav.pose
    lat, lon, h = enu2geodetic(SITE, pose[:, 0], pose[:, 1], pose[:, 2])
    e, n = geodetic2projected(UTM32, lat, lon)
    conv = np.array(
        [pyproj.Proj(UTM32).get_factors(b, a).meridian_convergence for a, b in zip(lat, lon)]
    )
    cols = {"time_s": p.nav.time_s, "easting_m": e, "northing_m": n, "height_m": h,
            "grid_heading_deg": np.degrees(pose[:, 3]) - conv,
            "pitch_deg": np.degrees(pose[:, 4]), "roll_deg": np.degrees(pose[:, 5]),
            "current_A": p.nav.current_A}  # fmt: skip
    write_csv(tmp_path / "nav.csv", cols)
    site = Site(SITE.lat_deg, SITE.lon_deg, SITE.height_m, UTM32)
    nav = read_nav(tmp_path / "nav.csv", site)
    np.testing.assert_allclose(nav.pose[:, :3], pose[:, :3], atol=2e-3)
    np.testing.assert_allclose(nav.pose[:, 3:], pose[:, 3:], atol=1e-8)
    cols["heading_deg"] = cols["grid_heading_deg"]
    write_csv(tmp_path / "both.csv", cols)
    with pytest.raises(InputError, match="give one"):
        read_nav(tmp_path / "both.csv", site)


def test_solve_with_a_utm_site_and_layout(enu_pass, tmp_path):
    """pass.toml [site] crs with the origin in UTM and layout.csv in UTM: the solve matches the
    ENU solve, and solution.csv carries easting and northing."""
    from arraycal.api import solve_dirs

    shutil.copytree(enu_pass / "enu", tmp_path / "utm")
    e, n = geodetic2projected(UTM32, SITE.lat_deg, SITE.lon_deg)
    toml = (tmp_path / "utm" / "pass.toml").read_text()
    toml = toml.replace(
        "[noise]",
        f'[site]\ncrs = "{UTM32}"\neasting_m = {float(e)!r}\nnorthing_m = {float(n)!r}\n'
        f"height_m = {SITE.height_m}\n\n[noise]",
    )
    (tmp_path / "utm" / "pass.toml").write_text(toml)
    layout = read_layout(enu_pass / "layout.csv")
    _utm_layout(layout, tmp_path / "layout_utm.csv")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        a = solve_dirs([enu_pass / "enu"], tmp_path / "sa", layout_path=enu_pass / "layout.csv")
        b = solve_dirs([tmp_path / "utm"], tmp_path / "sb", layout_path=tmp_path / "layout_utm.csv")
    assert a.sensors and len(a.sensors) == len(b.sensors)
    for sa, sb in zip(a.sensors, b.sensors):
        np.testing.assert_allclose(sb.pose[:3], sa.pose[:3], atol=2e-3)
        np.testing.assert_allclose(np.degrees(sb.pose[3:]), np.degrees(sa.pose[3:]), atol=5e-3)
    header = (tmp_path / "sb" / "solution.csv").read_text().splitlines()
    assert "easting_m" in next(ln for ln in header if ln.startswith("sensor_id"))


def test_geodetic_and_projected_positions_agree(tmp_path):
    """The same sensors as lat/lon and as UTM: one ENU layout."""
    lat = SITE.lat_deg + np.array([0.01, -0.02, 0.0])
    lon = SITE.lon_deg + np.array([0.0, 0.03, -0.04])
    e, n = geodetic2projected(UTM32, lat, lon)
    ids = np.array(["A", "B", "C"], dtype=object)
    write_csv(
        tmp_path / "g.csv",
        {"sensor_id": ids, "lat_deg": lat, "lon_deg": lon, "depth_m": [20.0] * 3},
    )
    write_csv(
        tmp_path / "p.csv",
        {"sensor_id": ids, "easting_m": e, "northing_m": n, "depth_m": [20.0] * 3},
    )
    site = Site(SITE.lat_deg, SITE.lon_deg, SITE.height_m, UTM32)
    a, b = read_layout(tmp_path / "g.csv", site), read_layout(tmp_path / "p.csv", site)
    np.testing.assert_allclose(b.pose[:, :3], a.pose[:, :3], atol=1e-6)
    np.testing.assert_allclose(
        a.pose[:, :3],
        np.column_stack(geodetic2enu(SITE, lat, lon, SITE.height_m - 20.0)),
        atol=1e-6,
    )


def test_plan_toml_site_crs_reads_a_utm_layout(tmp_path):
    """plan.toml [site] with crs and its origin in UTM: the plan reads a UTM layout.csv into
    the same site ENU as the ENU layout (what plan_to_dir does)."""
    from arraycal.data import Layout
    from arraycal.io.planfile import read_plan_config

    text = (ROOT / "scenarios" / "array24-site.toml").read_text()
    e, n = geodetic2projected(UTM32, SITE.lat_deg, SITE.lon_deg)
    text = text.split("[site]")[0] + (
        f'[site]\ncrs = "{UTM32}"\neasting_m = {float(e)!r}\nnorthing_m = {float(n)!r}\n'
        f"height_m = {SITE.height_m}\n"
    )
    (tmp_path / "plan.toml").write_text(text)
    config = read_plan_config(tmp_path / "plan.toml")
    assert config.site.crs == UTM32
    assert config.site.lat_deg == pytest.approx(SITE.lat_deg, abs=1e-9)
    pose = np.array([[-30.0, 10.0, -25.0, 0.3, 0.01, -0.02], [40.0, -20.0, -27.0, 2.0, 0.0, 0.03]])
    truth = Layout(["A", "B"], pose, np.full((2, 2), np.nan))
    _utm_layout(truth, tmp_path / "layout.csv")
    got = read_layout(tmp_path / "layout.csv", config.site)
    np.testing.assert_allclose(got.pose[:, :3], pose[:, :3], atol=1e-6)
    np.testing.assert_allclose(got.pose[:, 3:], pose[:, 3:], atol=1e-8)
