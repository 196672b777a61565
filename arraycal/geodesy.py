"""Site ENU <-> WGS84 geodetic, via pymap3d (a well-kept library for exactly this).

The local frame is east-north-up in metres about a site origin (``lat_deg``, ``lon_deg``,
``height_m``, WGS84 ellipsoidal height); x east, y north, z up. Headings in the local frame are
true-north headings (the ENU y axis points to true north at the origin).
"""

from dataclasses import dataclass

import numpy as np
import pymap3d

from .errors import InputError


@dataclass(frozen=True)
class Site:
    lat_deg: float
    lon_deg: float
    height_m: float = 0.0

    @classmethod
    def from_table(cls, table, path=None):
        """From a ``[site]`` TOML table (pass.toml or plan.toml)."""
        try:
            site = cls(
                float(table["lat_deg"]), float(table["lon_deg"]), float(table.get("height_m", 0.0))
            )
        except (KeyError, TypeError, ValueError) as err:
            raise InputError(f"[site] needs numbers lat_deg and lon_deg ({err})", path) from None
        if not (-90 <= site.lat_deg <= 90 and -180 <= site.lon_deg <= 360):
            raise InputError(f"[site] latitude/longitude out of range: {site}", path)
        return site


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
