"""What a crew's instruments write, turned into the contract's streams (extensions of pass.toml).

Every table is optional; without them a pass is the contract's plain nav.csv and monitor.csv::

    [site]      lat_deg, lon_deg, height_m   # WGS84 origin of site ENU: height_m is the
                                             # ellipsoidal height of the sea surface there
    [nav]       file = "nav.csv"             # or an RTKLIB solution, e.g. "rover.pos"
                format = "csv"               # "csv" or "rtklib"
                attitude = "attitude.csv"    # rtklib: time_s, heading/pitch/roll_deg, current_A
                drop_quality = ["float", "single"]   # rtklib: solutions to leave out
    [monitor]   file = "monitor.csv"         # or an IAGA-2002 file
                format = "csv"               # "csv" or "iaga2002"
    [time]      origin_utc = "2024-03-01T00:00:00"   # survey clock zero, for absolute times
                offset_s = { nav = -18.0, attitude = 0.0, monitor = 0.0, sensors = 0.0 }
    [coil]      lever_arm_m = [0.0, -1.2, -0.4]      # navigation reference point -> coil
                                                     # centre, body axes (starboard, forward, up)
                mounting_deg = [0.5, 0.0, 0.0]       # coil frame from the attitude sensor's:
                                                     # heading, pitch, roll (small, fixed)

A nav.csv may give ``lat_deg, lon_deg, height_m`` instead of ``x_m, y_m, z_m`` when ``[site]``
is given; a stream's declared offset is added to its times (``time + offset`` is the survey
clock). The lever arm is applied with the attitude at each epoch; headings stay true-north
headings (no projected grid is used, so there is no meridian convergence to apply).
"""

import warnings
from pathlib import Path

import numpy as np

from ..checks import number
from ..data import Nav, Series
from ..errors import InputError
from ..frames import matrix2angles, world2body_matrix
from ..geodesy import Site, geodetic2enu
from .iaga import parse_utc, read_iaga2002
from .rtklib import QUALITY, read_attitude, read_pos
from .streams import read_monitor, read_nav

STREAMS = ("nav", "attitude", "monitor", "sensors")


def site_of(meta, path):
    return Site.from_table(meta["site"], path) if "site" in meta else None


def time_offsets(meta, path):
    """Declared clock offsets per stream (s), from ``[time] offset_s``."""
    table = meta.get("time", {}).get("offset_s", {})
    if not isinstance(table, dict) or set(table) - set(STREAMS):
        raise InputError(f"[time] offset_s must be a table with keys from {STREAMS}", path)
    return {
        k: number(table.get(k, 0.0), f"[time] offset_s.{k}", path, expect="a number of seconds")
        for k in STREAMS
    }


def _origin(meta, path, why):
    if "origin_utc" not in meta.get("time", {}):
        raise InputError(f"[time] origin_utc is needed to read {why} (absolute times)", path)
    return parse_utc(meta["time"]["origin_utc"], path)


def _file(d, table, default):
    name = table.get("file", default)
    if not isinstance(name, str) or not name:
        raise InputError(f"file = {name!r} is not a file name", d / "pass.toml")
    return d / name


def navigation(d, meta):
    """Coil navigation of pass directory ``d`` (a ``Nav``) from whatever ``[nav]`` names, on the
    survey clock, in site ENU, at the coil centre in the coil's axes."""
    toml = d / "pass.toml"
    table = meta.get("nav", {})
    fmt = table.get("format", "csv")
    site, offsets = site_of(meta, toml), time_offsets(meta, toml)
    if fmt == "csv":
        nav = read_nav(_file(d, table, "nav.csv"), site)
        nav = Nav(nav.time_s + offsets["nav"], nav.pose, nav.current_A)
    elif fmt == "rtklib":
        nav = _rtklib(d, table, meta, site=site, offsets=offsets, toml=toml)
    else:
        raise InputError(f"[nav] format = {fmt!r}: arraycal reads 'csv' or 'rtklib'", toml)
    return _mounted(nav, meta.get("coil", {}), toml)


def _rtklib(d, table, meta, *, site, offsets, toml):
    if site is None:
        raise InputError("[nav] format = 'rtklib' needs [site] (the local frame's origin)", toml)
    if "attitude" not in table:
        raise InputError("[nav] format = 'rtklib' needs attitude = '<attitude log>.csv'", toml)
    pos_path = _file(d, table, "nav.pos")
    t, lat, lon, h, q = read_pos(pos_path, _origin(meta, toml, pos_path.name))
    t = t + offsets["nav"]
    drop = table.get("drop_quality", [])
    unknown = set(drop) - set(QUALITY.values())
    if unknown:
        raise InputError(f"[nav] drop_quality: unknown {sorted(unknown)}", toml)
    names = np.array([QUALITY.get(int(v), "unknown") for v in q])
    weak = names != "fix"
    if weak.any():
        kinds = ", ".join(f"{n} {k}" for k, n in zip(*np.unique(names[weak], return_counts=True)))
        said = "left out" if set(names[weak]) <= set(drop) else "kept (see [nav] drop_quality)"
        warnings.warn(
            f"{pos_path}: {weak.sum()} solutions are not fixed ({kinds}): {said}", stacklevel=4
        )
    keep = ~np.isin(names, list(drop))
    if keep.sum() < 2:
        raise InputError("fewer than two solutions left after drop_quality", pos_path)
    t, lat, lon, h = t[keep], lat[keep], lon[keep], h[keep]
    ta, att, current = read_attitude(_file(d, {"file": table["attitude"]}, ""))
    ta = ta + offsets["attitude"]
    if ta[0] > t[-1] or ta[-1] < t[0]:
        raise InputError(
            f"attitude log covers {ta[0]:.3f}-{ta[-1]:.3f} s and the .pos file {t[0]:.3f}-"
            f"{t[-1]:.3f} s (after their declared offsets): they do not overlap",
            d / table["attitude"],
        )
    inside = (t >= ta[0]) & (t <= ta[-1])
    t, lat, lon, h = t[inside], lat[inside], lon[inside], h[inside]
    e, n, u = geodetic2enu(site, lat, lon, h)
    unwrapped = np.unwrap(att, axis=0)
    pose = np.column_stack([e, n, u] + [np.interp(t, ta, unwrapped[:, i]) for i in range(3)])
    # the current is a switched level: hold the last logged value
    k = np.clip(np.searchsorted(ta, t, side="right") - 1, 0, ta.size - 1)
    return Nav(t, pose, current[k])


def _mounted(nav, coil, toml):
    """The navigation reference point moved to the coil centre by the lever arm (body axes,
    turned with each epoch's attitude) and the attitude turned by the mounting angles."""
    lever = _vector(coil, "lever_arm_m", toml)
    mount = np.radians(_vector(coil, "mounting_deg", toml))
    if not lever.any() and not mount.any():
        return nav
    c_gb = world2body_matrix(nav.pose[:, 3], nav.pose[:, 4], nav.pose[:, 5])
    pose = nav.pose.copy()
    pose[:, :3] += np.einsum("nji,j->ni", c_gb, lever)  # C_b^g lever
    if mount.any():
        c = world2body_matrix(*mount) @ c_gb
        pose[:, 3:] = np.unwrap(np.stack(matrix2angles(c), axis=-1), axis=0)
    return Nav(nav.time_s, pose, nav.current_A)


def _vector(table, key, toml):
    v = table.get(key, [0.0, 0.0, 0.0])
    try:
        arr = np.asarray(v, float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise InputError(f"[coil] {key} must be three numbers, got {v!r}", toml)
    return arr


def monitor(d, meta, override=None):
    """The monitor ``Series`` (ENU, survey clock) named by ``[monitor]``, or None. A file given
    on the command line (``override``) replaces it; its format is IAGA-2002 if its first line
    says so, else the contract's CSV."""
    toml = d / "pass.toml"
    table = meta.get("monitor", {})
    fmt = table.get("format", "csv")
    path = _file(d, table, "monitor.csv")
    if override is not None:
        path = Path(override)
        fmt = "iaga2002" if _looks_iaga(path) else "csv"
    elif "file" not in table and not path.exists():
        return None
    if fmt == "csv":
        series = read_monitor(path)
    elif fmt == "iaga2002":
        series = Series(*read_iaga2002(path, _origin(meta, toml, path.name)))
    else:
        raise InputError(f"[monitor] format = {fmt!r}: arraycal reads 'csv' or 'iaga2002'", toml)
    return Series(series.time_s + time_offsets(meta, toml)["monitor"], series.b_nT)


def _looks_iaga(path):
    try:
        with open(path, encoding="ascii", errors="replace") as f:
            return "IAGA-2002" in f.readline()
    except OSError:
        return False
