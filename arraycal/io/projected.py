"""Positions and headings of nav.csv and layout.csv in whatever coordinates the file gives.

Horizontal positions, by column names (one set per file; ``x_m`` wins if several are there):

- ``x_m, y_m`` (and ``z_m``): site ENU, the contract's own;
- ``lat_deg, lon_deg``: WGS84, with a ``[site]`` origin;
- ``easting_m, northing_m``: the projected CRS that ``[site] crs`` names (such as
  ``"EPSG:32650"``, UTM zone 50N), converted through pyproj to WGS84 and then to site ENU.

With geodetic or projected positions the vertical is ``height_m`` (nav.csv: WGS84 ellipsoidal
height of the coil centre) or ``depth_m`` (layout.csv: depth below the sea surface, which is
the site's ``height_m``).

Headings: ``heading_deg`` is always from true north (the contract's meaning, in every file and
every coordinate kind: a gyro, a GNSS compass or an INS gives true headings, and so do the
attitude logs and NMEA sentences). ``grid_heading_deg`` instead is from the grid north of
``[site] crs`` (a heading read off a UTM chart or a layout drawn in UTM); it becomes a true
heading by adding the grid convergence at the row's own position
(``arraycal.geodesy.grid_convergence_deg``). A file gives one of the two, not both.
"""

import numpy as np

from ..errors import InputError
from ..geodesy import enu2geodetic, geodetic2enu, grid_convergence_deg, projected2geodetic

GEODETIC = ("lat_deg", "lon_deg")
PROJECTED = ("easting_m", "northing_m")


def position_kind(t, site):
    """'enu', 'geodetic' or 'projected': which horizontal columns table ``t`` gives."""
    if t.has("x_m") or not (all(t.has(c) for c in GEODETIC) or all(t.has(c) for c in PROJECTED)):
        return "enu"
    kind = "geodetic" if all(t.has(c) for c in GEODETIC) else "projected"
    if site is None:
        raise InputError(
            f"positions are {'/'.join(GEODETIC if kind == 'geodetic' else PROJECTED)} but no "
            "[site] origin is known (give it in pass.toml or the plan file)",
            t.path,
        )
    if kind == "projected" and site.crs is None:
        raise InputError(
            "positions are easting_m/northing_m but [site] names no crs (for example "
            "crs = 'EPSG:32650'): the projected CRS must be declared",
            t.path,
        )
    return kind


def enu_positions(t, site, vertical):
    """Site ENU (n, 3) m from table ``t``: its ``x_m, y_m, z_m`` or its geodetic/projected
    columns with the ``vertical`` column, ``"height_m"`` (ellipsoidal) or ``"depth_m"`` (below
    the site's sea surface)."""
    kind = position_kind(t, site)
    if kind == "enu":
        t.require(("x_m", "y_m", "z_m"))
        return t.numbers(("x_m", "y_m", "z_m"))
    cols = GEODETIC if kind == "geodetic" else PROJECTED
    t.require((*cols, vertical))
    a, b, v = (t.number(c) for c in (*cols, vertical))
    if kind == "geodetic":
        lat, lon = a, b
    else:
        lat, lon = projected2geodetic(site.crs, a, b)
        if not np.all(np.isfinite(lat) & np.isfinite(lon)):
            k = int(np.flatnonzero(~(np.isfinite(lat) & np.isfinite(lon)))[0])
            raise InputError(
                f"easting/northing ({a[k]:g}, {b[k]:g}) lie outside {site.crs}",
                t.path,
                int(t.lines[k]),
                "easting_m",
            )
    height = site.height_m - v if vertical == "depth_m" else v
    return np.column_stack(geodetic2enu(site, lat, lon, height))


def true_headings_deg(t, site, xyz, required=True):
    """True headings (deg) of table ``t``'s rows, at site ENU positions ``xyz`` (n, 3): its
    ``heading_deg``, or its ``grid_heading_deg`` plus the grid convergence there. None when
    neither column is there and not ``required``."""
    if t.has("heading_deg") and t.has("grid_heading_deg"):
        raise InputError(
            "both heading_deg (true north) and grid_heading_deg (grid north): give one",
            t.path,
            column="grid_heading_deg",
        )
    if t.has("grid_heading_deg"):
        if site is None or site.crs is None:
            raise InputError(
                "grid_heading_deg needs [site] crs (the grid whose north it is measured from)",
                t.path,
                column="grid_heading_deg",
            )
        lat, lon, _ = enu2geodetic(site, xyz[:, 0], xyz[:, 1], xyz[:, 2])
        return t.number("grid_heading_deg") + grid_convergence_deg(site.crs, lat, lon)
    if not required and not t.has("heading_deg"):
        return None
    return t.number("heading_deg")
