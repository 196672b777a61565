"""Site ENU <-> WGS84 geodetic (pymap3d), and a declared projected CRS <-> WGS84 (pyproj).

The local frame is east-north-up in metres about a site origin (``lat_deg``, ``lon_deg``,
``height_m``, WGS84 ellipsoidal height); x east, y north, z up. Headings in the local frame are
true-north headings (the ENU y axis points to true north at the origin).

A site may also name a projected CRS (``[site] crs = "EPSG:32650"``, UTM zone 50N), in which
files may give ``easting_m, northing_m`` (and the origin itself, instead of lat/lon). Those go
through pyproj to WGS84 latitude and longitude and then to site ENU as geodetic positions do.
pyproj's step from the CRS's datum to WGS84 is its default transformation: for a CRS on WGS84
(UTM ``EPSG:326xx``/``327xx``) it is exact; on another datum (ETRS89, NAD83, CGCS2000) it may be a
ballpark of up to about a metre, the same for every file of the survey given in that CRS.

Grid convergence: ``grid_convergence_deg`` is the angle from true north to grid north, clockwise
(east) positive: pyproj's ``meridian_convergence`` (positive east of a UTM zone's central
meridian in the northern hemisphere). A heading measured from grid north becomes a true heading
by adding it: ``true = grid + convergence``.
"""

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import pymap3d

from .errors import InputError


@dataclass(frozen=True)
class Site:
    lat_deg: float
    lon_deg: float
    height_m: float = 0.0
    crs: str | None = None  # a projected CRS that files may use ("EPSG:32650"), or None

    @classmethod
    def from_table(cls, table, path=None):
        """From a ``[site]`` TOML table (pass.toml or plan.toml): ``lat_deg, lon_deg`` or, with
        ``crs``, ``easting_m, northing_m``; ``height_m`` (default 0)."""
        crs = table.get("crs")
        if crs is not None:
            crs = _checked_crs(crs, path)
        projected_origin = crs is not None and "lat_deg" not in table and "lon_deg" not in table
        keys = ("easting_m", "northing_m") if projected_origin else ("lat_deg", "lon_deg")
        try:
            a, b = (float(table[k]) for k in keys)
            height = float(table.get("height_m", 0.0))
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(
                f"[site] needs numbers {keys[0]} and {keys[1]} ({err})", path
            ) from None
        if not all(np.isfinite([a, b, height])):
            raise InputError(f"[site] {keys[0]}, {keys[1]} and height_m must be finite", path)
        if projected_origin:
            a, b = (float(v) for v in projected2geodetic(crs, a, b))
        site = cls(a, b, height, crs)
        if not (-90 <= site.lat_deg <= 90 and -180 <= site.lon_deg <= 360):
            raise InputError(f"[site] latitude/longitude out of range: {site}", path)
        return site


def _checked_crs(crs, path):
    import pyproj

    if not isinstance(crs, str) or not crs.strip():
        raise InputError(f"[site] crs must be a CRS name such as 'EPSG:32650', got {crs!r}", path)
    try:
        parsed = pyproj.CRS.from_user_input(crs)
    except pyproj.exceptions.CRSError as err:
        raise InputError(f"[site] crs = {crs!r} is not a CRS pyproj knows ({err})", path) from None
    if not parsed.is_projected:
        raise InputError(
            f"[site] crs = {crs!r} ({parsed.name}) is not projected: give a projected CRS "
            "(easting/northing in metres, such as UTM 'EPSG:32650'); geodetic positions need "
            "no crs (lat_deg, lon_deg)",
            path,
        )
    flat = parsed.sub_crs_list[0] if parsed.is_compound else parsed  # (a height's aside)
    axes = [a for a in flat.axis_info if a.direction in ("east", "north")] or flat.axis_info[:2]
    units = {a.unit_name for a in axes if abs(a.unit_conversion_factor - 1.0) > 1e-12}
    if units:  # the columns are easting_m, northing_m: read as feet, 3.3 times off
        raise InputError(
            f"[site] crs = {crs!r} ({parsed.name}) is in {', '.join(sorted(units))}: the files' "
            "easting_m and northing_m are metres; give the CRS's metric form",
            path,
        )
    return crs


@lru_cache(maxsize=8)
def _transformers(crs):
    import pyproj

    inverse = pyproj.Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    return inverse, pyproj.Transformer.from_crs("EPSG:4326", crs, always_xy=True)


def projected2geodetic(crs, easting_m, northing_m):
    """Easting and northing (m) in the projected ``crs`` to WGS84 (lat_deg, lon_deg)."""
    lon, lat = _transformers(crs)[0].transform(
        np.asarray(easting_m, float), np.asarray(northing_m, float)
    )
    return np.asarray(lat), np.asarray(lon)


def geodetic2projected(crs, lat_deg, lon_deg):
    """WGS84 (lat_deg, lon_deg) to (easting_m, northing_m) in the projected ``crs``."""
    e, n = _transformers(crs)[1].transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
    return np.asarray(e), np.asarray(n)


def grid_convergence_deg(crs, lat_deg, lon_deg, step_m=1.0):
    """Angle (deg, clockwise positive) from true north to the grid north of ``crs`` at WGS84
    (lat_deg, lon_deg): the true azimuth of a short step (``step_m``) along grid north, taken
    in the local ENU frame of the point. Arrays broadcast."""
    lat, lon = np.broadcast_arrays(np.asarray(lat_deg, float), np.asarray(lon_deg, float))
    e, n = geodetic2projected(crs, lat, lon)
    lat2, lon2 = projected2geodetic(crs, e, n + step_m)
    lat1, lon1 = projected2geodetic(crs, e, n - step_m)
    de, dn, _ = pymap3d.geodetic2enu(lat2, lon2, 0.0, lat1, lon1, 0.0)
    return np.degrees(np.arctan2(de, dn))


def enu2geodetic(site, x_m, y_m, z_m=0.0):
    """Site ENU (m) to WGS84 (lat_deg, lon_deg, height_m); arrays broadcast."""
    lat, lon, h = pymap3d.enu2geodetic(
        np.asarray(x_m, float),
        np.asarray(y_m, float),
        np.asarray(z_m, float),
        site.lat_deg,
        site.lon_deg,
        site.height_m,
    )
    return np.asarray(lat), (np.asarray(lon) + 180.0) % 360.0 - 180.0, np.asarray(h)


def geodetic2enu(site, lat_deg, lon_deg, height_m=0.0):
    """WGS84 (deg, deg, m) to site ENU (x_m, y_m, z_m); arrays broadcast."""
    e, n, u = pymap3d.geodetic2enu(
        np.asarray(lat_deg, float),
        np.asarray(lon_deg, float),
        np.asarray(height_m, float),
        site.lat_deg,
        site.lon_deg,
        site.height_m,
    )
    return np.asarray(e), np.asarray(n), np.asarray(u)
