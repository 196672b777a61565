# ruff: noqa: E501  (the excerpts keep their programs' own line layouts)
"""IAGA-2002 files as USGS writes them (issue 16): variation HDZF with DECBAS, one-second HEZF,
the placing of interval values by the header's Data Interval Type.

Provenance: the headers are written here by hand to the layout of USGS Geomagnetism Program
files (as its geomag-algorithms writer produces them for Boulder, BOU); the numbers are made up.
"""

from datetime import datetime, timedelta

import numpy as np
import pytest

from arraycal.errors import InputError
from arraycal.io.iaga import read_iaga2002, write_iaga2002

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")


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


@pytest.mark.parametrize("encoding", ["utf-8", "latin-1"])
def test_a_station_name_outside_ascii_is_read(tmp_path, encoding):
    # the format says ASCII; an observatory's header may still spell Tromsø as it is spelled
    path = _write_hdzf(tmp_path / "bou.min")
    want = read_iaga2002(path, T0)
    text = path.read_text().replace("Boulder", "Tromsø")
    assert "Tromsø" in text
    path.write_bytes(text.encode(encoding))
    for a, b in zip(read_iaga2002(path, T0), want):
        np.testing.assert_array_equal(a, b)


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
    write_iaga2002(tmp_path / "m.sec", t, b, origin_utc=T0, elements=elements, decbas=5527)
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
