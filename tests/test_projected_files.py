# ruff: noqa: E501  (the excerpts keep their programs' own line layouts)
"""Projected coordinates (issue 16): [site] crs, layout.csv and nav.csv in UTM, grid headings
turned true by the grid convergence, checked against pyproj's own Proj.get_factors."""

import shutil
import warnings

import numpy as np
import pyproj
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from arraycal.errors import InputError
from arraycal.geodesy import (
    Site,
    enu2geodetic,
    geodetic2enu,
    geodetic2projected,
    grid_convergence_deg,
)
from arraycal.io.csvfile import write_csv
from arraycal.io.passdir import read_layout, read_pass, write_layout, write_pass
from arraycal.io.streams import read_nav
from arraycal.simulate import simulate

from .conftest import ROOT, scenario

pytestmark = pytest.mark.filterwarnings("ignore:not determined by the data")
SITE = Site(54.33, 10.17, 41.5)
UTM32 = "EPSG:32632"  # WGS 84 / UTM zone 32N: central meridian 9 E, so SITE is 1.17 deg east


@pytest.fixture(scope="module")
def enu_pass(tmp_path_factory):
    d = tmp_path_factory.mktemp("realfiles")
    passes, _, layout = simulate(scenario(), "H-H(5)", seed=11)
    write_pass(passes[0], d / "enu")
    write_layout(layout, d / "layout.csv")
    return d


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
        ("EPSG:2229", "is in US survey foot: the files' easting_m and northing_m are metres"),
        ("EPSG:2229+6360", "is in US survey foot"),
    ):
        with pytest.raises(InputError, match=why):
            Site.from_table({"crs": bad, "lat_deg": 54.0, "lon_deg": 10.0}, "pass.toml")


def test_a_metric_crs_with_a_height_in_feet_or_as_wkt_is_taken():
    # only the eastings and northings are read: a compound CRS's height is not
    for crs in ("EPSG:32632+6360", pyproj.CRS(UTM32).to_wkt(version="WKT1_GDAL")):
        assert Site.from_table({"crs": crs, "lat_deg": 54.0, "lon_deg": 10.0}).crs == crs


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
