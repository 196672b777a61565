"""What a crew's instruments write, turned into the contract's streams (extensions of pass.toml).

Every table is optional; without them a pass is the contract's plain nav.csv and monitor.csv::

    [site]      lat_deg, lon_deg, height_m   # WGS84 origin of site ENU: height_m is the
                                             # ellipsoidal height of the sea surface there
                crs = "EPSG:32650"           # a projected CRS the files may use (then the
                                             # origin may be easting_m, northing_m instead)
    [nav]       file = "nav.csv"             # or an RTKLIB solution ("rover.pos") or an
                                             # NMEA log ("nav.nmea")
                format = "csv"               # "csv", "rtklib" or "nmea"
                attitude = "attitude.csv"    # time_s, heading/pitch/roll_deg, current_A:
                                             # needed for rtklib; for nmea it replaces the
                                             # log's HDT/THS/PASHR attitude
                current = "current.csv"      # nmea: time_s, current_A (if no attitude log)
                drop_quality = ["float", "single"]   # rtklib, nmea: solutions to leave out
                geoid_separation_m = 2.1     # nmea: for GGA sentences that lack it
    [monitor]   file = "monitor.csv"         # or an IAGA-2002 file
                format = "csv"               # "csv" or "iaga2002"
                declination_baseline_min = 552.7   # iaga2002: where a variation file gives
                                             # no '# DECBAS' (or "absolute")
    [time]      origin_utc = "2024-03-01T00:00:00"   # survey clock zero, for absolute times
                gpst_to_utc = true           # rtklib: GPST .pos times to UTC by leap seconds
                offset_s = { nav = 0.0, attitude = 0.0, current = 0.0, monitor = 0.0,
                             sensors = 0.0 }
    [coil]      lever_arm_m = [0.0, -1.2, -0.4]      # navigation reference point -> coil
                                                     # centre, body axes (starboard, forward, up)
                mounting_deg = [0.5, 0.0, 0.0]       # coil frame from the attitude sensor's:
                                                     # heading, pitch, roll (small, fixed)

Positions: a nav.csv may give ``lat_deg, lon_deg, height_m`` (with ``[site]``) or
``easting_m, northing_m, height_m`` (with ``[site] crs``) instead of ``x_m, y_m, z_m``, and
layout.csv likewise with ``depth_m`` (``arraycal.io.projected``).

Headings: every ``heading_deg`` (nav.csv, layout.csv, the attitude log, NMEA's HDT/THS/PASHR)
is from true north; ``grid_heading_deg`` in nav.csv or layout.csv is from the grid north of
``[site] crs`` and is turned true by the grid convergence at each row's position.

Clocks: the survey clock counts seconds from ``[time] origin_utc``, a UTC instant. A stream's
declared offset is added to its times (``time + offset`` is the survey clock). An RTKLIB .pos
file whose column header says ``GPST`` is first turned into UTC with the leap seconds of its
dates (``arraycal.io.leapseconds``: 18 s since 2017), ``JST`` by 9 h, ``UTC`` as written; then
``offset_s.nav`` is added, for what is left (a receiver latency, say): it no longer carries the
leap seconds. Set ``gpst_to_utc = false`` to keep the old way (times as written, the leap
seconds given by hand in ``offset_s.nav``). An ``offset_s.nav`` equal to minus the leap
seconds while they are applied would count them twice and is refused. NMEA times are UTC.

The lever arm is applied with the attitude at each epoch; the mounting turns the attitude.
"""

import os
import warnings
from pathlib import Path

import numpy as np

from ..checks import number
from ..data import Nav, Series
from ..errors import InputError
from ..frames import matrix2angles, world2body_matrix
from ..geodesy import Site, geodetic2enu
from .csvfile import read_table
from .iaga import parse_utc, read_iaga2002
from .nmea import QUALITY_NAMES, read_nmea
from .rtklib import QUALITY, read_attitude, read_pos
from .streams import read_monitor, read_nav, spikes

STREAMS = ("nav", "attitude", "current", "monitor", "sensors")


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


NAV_FILES = {"rtklib": "nav.pos", "nmea": "nav.nmea"}  # [nav] file where it names none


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
    elif fmt in ("rtklib", "nmea"):
        if site is None:
            raise InputError(
                f"[nav] format = {fmt!r} needs [site] (the local frame's origin)", toml
            )
        nav = (
            _rtklib(d, table, meta, site=site, offsets=offsets)
            if fmt == "rtklib"
            else _nmea(d, table, meta, site=site, offsets=offsets)
        )
    else:
        raise InputError(f"[nav] format = {fmt!r}: arraycal reads 'csv', 'rtklib' or 'nmea'", toml)
    nav = _mounted(nav, meta.get("coil", {}), toml)
    if fmt != "csv":
        _on_the_surface(nav, _file(d, table, NAV_FILES[fmt]))
    return nav


def _on_the_surface(nav, path):
    """InputError unless the coil rides within SURFACE_M of the site's height (the sea
    surface's, [site] height_m) in the median, the earth's curvature taken off (the plane ENU
    falls below the surface by d^2 / 2R at d from the origin)."""
    e, n, u = nav.pose[:, :3].T
    rise = float(np.median(u + (e * e + n * n) / (2 * EARTH_RADIUS_M)))
    if abs(rise) > SURFACE_M:
        raise InputError(
            f"the coil is {abs(rise):.1f} m {'below' if rise < 0 else 'above'} the site's "
            "[site] height_m (the sea surface's ellipsoidal height) in the median: heights "
            "above the geoid read as ellipsoidal (give [nav] geoid_separation_m), a lever arm "
            "left out, or a height_m of another datum?",
            path,
        )


def _rtklib(d, table, meta, *, site, offsets):
    toml = d / "pass.toml"
    if "attitude" not in table:
        raise InputError("[nav] format = 'rtklib' needs attitude = '<attitude log>.csv'", toml)
    pos_path = _file(d, table, NAV_FILES["rtklib"])
    to_utc = meta.get("time", {}).get("gpst_to_utc", True)
    if not isinstance(to_utc, bool):
        raise InputError(f"[time] gpst_to_utc must be true or false, got {to_utc!r}", toml)
    info = {}
    t, lat, lon, h, q = read_pos(
        pos_path, _origin(meta, toml, pos_path.name), to_utc=to_utc, info=info
    )
    leaps = info["shift_s"] if info["system"] == "GPST" else set()
    twice = [n for n in leaps if abs(offsets["nav"] + n) < 0.5]
    if twice:
        raise InputError(
            f"[time] offset_s.nav = {offsets['nav']:g} is minus the {twice[0]} leap seconds "
            f"that arraycal already takes off {pos_path.name}'s GPST times: remove it (or set "
            "[time] gpst_to_utc = false to convert by hand)",
            toml,
        )
    if info["geoid_line"] is not None:  # RTKLIB's out-height = geodetic: above the geoid
        sep = _separation(table, toml)
        if sep is None:
            raise InputError(
                "heights are above the geoid (RTKLIB's out-height = geodetic), not the "
                "ellipsoid: give [nav] geoid_separation_m (the geoid's height above the "
                "ellipsoid at the site) or write the file with ellipsoidal heights",
                pos_path,
                info["geoid_line"],
            )
        h = h + sep
    names = np.array([QUALITY.get(int(v), "unknown") for v in q])
    t, lat, lon, h = _quality(
        table, toml, pos_path, names, t=t + offsets["nav"], lat=lat, lon=lon, h=h
    )
    ta, att, current = read_attitude(_file(d, {"file": table["attitude"]}, ""))
    ta = ta + offsets["attitude"]
    return _track(
        site,
        (t, lat, lon, h),
        pos_path,
        (ta, att),
        current=(ta, current),
        log_path=d / table["attitude"],
    )


def _nmea(d, table, meta, *, site, offsets):
    toml = d / "pass.toml"
    path = _file(d, table, NAV_FILES["nmea"])
    sep = _separation(table, toml)
    log = read_nmea(path, _origin(meta, toml, path.name), geoid_separation_m=sep)
    t = log.time_s + offsets["nav"]
    h = log.height_m
    if np.isnan(h).any():
        warnings.warn(
            f"{path}: positions from RMC (no GGA) carry no height: the antenna is taken at "
            "the sea surface ([site] height_m)",
            stacklevel=4,
        )
        h = np.where(np.isnan(h), site.height_m, h)
    t, lat, lon, h = _quality(
        table, toml, path, log.quality, t=t, lat=log.lat_deg, lon=log.lon_deg, h=h
    )
    if "attitude" in table:
        att_path = _file(d, {"file": table["attitude"]}, "")
        ta, att, current = read_attitude(att_path)
        ta = ta + offsets["attitude"]
        return _track(
            site, (t, lat, lon, h), path, (ta, att), current=(ta, current), log_path=att_path
        )
    if not log.attitude_time_s.size:
        raise InputError(
            "the NMEA log has no roll and pitch (no PASHR sentence read): give [nav] attitude = "
            "'<attitude log>.csv' (time_s, heading_deg, pitch_deg, roll_deg, current_A)",
            path,
        )
    if "current" not in table:
        raise InputError(
            "[nav] format = 'nmea' needs the coil current: current = '<log>.csv' (time_s, "
            "current_A) or attitude = '<attitude log>.csv'",
            toml,
        )
    cur_path = _file(d, {"file": table["current"]}, "")
    ct = read_table(cur_path, ("time_s", "current_A"))
    tc = ct.number("time_s")
    bad = np.flatnonzero(np.diff(tc) <= 0)
    if bad.size:
        raise InputError("time_s does not increase", cur_path, int(ct.lines[bad[0] + 1]), "time_s")
    # attitude at the PASHR epochs (inside the headings' span): heading from HDT/THS where
    # the log has them, else PASHR's own
    th, ta = log.heading_time_s, log.attitude_time_s
    inside = (ta >= th[0]) & (ta <= th[-1]) if th.size else np.zeros(ta.size, bool)
    if not inside.any():
        raise InputError(
            "the NMEA log has no true heading (HDT, THS or PASHR) at its PASHR times", path
        )
    heading = np.interp(ta[inside], th, np.unwrap(np.radians(log.heading_deg)))
    att = np.column_stack(
        [heading, np.radians(log.pitch_deg[inside]), np.radians(log.roll_deg[inside])]
    )
    ta = ta[inside] + offsets["nav"]
    return _track(
        site,
        (t, lat, lon, h),
        path,
        (ta, att),
        current=(tc + offsets["current"], ct.number("current_A")),
        log_path=cur_path,
    )


def _quality(table, toml, path, names, *, t, lat, lon, h):
    """Leave out the solution kinds ``[nav] drop_quality`` names; warn of any not fixed."""
    drop = table.get("drop_quality", [])
    if not isinstance(drop, list):
        raise InputError(f"[nav] drop_quality must be a list of names, got {drop!r}", toml)
    known = set(QUALITY.values()) | set(QUALITY_NAMES)
    unknown = {str(x) for x in drop} - known
    if unknown:
        raise InputError(
            f"[nav] drop_quality: unknown {sorted(unknown)} (known: {sorted(known)})", toml
        )
    weak = names != "fix"
    if weak.any():
        kinds = ", ".join(f"{n} {k}" for k, n in zip(*np.unique(names[weak], return_counts=True)))
        said = "left out" if set(names[weak]) <= set(drop) else "kept (see [nav] drop_quality)"
        warnings.warn(
            f"{path}: {weak.sum()} solutions are not fixed ({kinds}): {said}", stacklevel=5
        )
    keep = ~np.isin(names, list(drop))
    if keep.sum() < 2:
        raise InputError("fewer than two solutions left after drop_quality", path)
    return t[keep], lat[keep], lon[keep], h[keep]


SURFACE_M = 15.0  # how far (m) the coil may ride from the site's height: tide, a datum's error
EARTH_RADIUS_M = 6.371e6


def _separation(table, toml):
    """``[nav] geoid_separation_m`` (m: the geoid's height above the ellipsoid), or None."""
    sep = table.get("geoid_separation_m")
    if sep is not None and (
        isinstance(sep, bool) or not isinstance(sep, int | float) or not np.isfinite(sep)
    ):
        raise InputError(f"[nav] geoid_separation_m must be metres, got {sep!r}", toml)
    return sep


def _track(site, fixes, fix_path, attitude, *, current, log_path):
    """Nav at the position epochs (inside the attitude log's span): ENU positions, attitude
    interpolated (unwrapped), the current held from its last logged value."""
    t, lat, lon, h = fixes
    ta, att = attitude
    if not ta.size or ta[0] > t[-1] or ta[-1] < t[0]:
        span = f"{ta[0]:.3f}-{ta[-1]:.3f} s" if ta.size else "nothing"
        raise InputError(
            f"the attitude covers {span} and {fix_path.name} {t[0]:.3f}-{t[-1]:.3f} s (after "
            "their declared offsets): they do not overlap",
            log_path,
        )
    inside = (t >= ta[0]) & (t <= ta[-1])
    t, lat, lon, h = t[inside], lat[inside], lon[inside], h[inside]
    if not t.size:
        raise InputError(
            f"no position of {fix_path.name} lies within the attitude's span "
            f"{ta[0]:.3f}-{ta[-1]:.3f} s (after their declared offsets)",
            log_path,
        )
    e, n, u = geodetic2enu(site, lat, lon, h)
    unwrapped = np.unwrap(att, axis=0)
    pose = np.column_stack([e, n, u] + [np.interp(t, ta, unwrapped[:, i]) for i in range(3)])
    # the current is a switched level: hold the last logged value
    tc, cur = current
    k = np.clip(np.searchsorted(tc, t, side="right") - 1, 0, tc.size - 1)
    return Nav(t, pose, cur[k])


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
    """The monitor ``Series`` (ENU, survey clock) named by ``[monitor]``, or None (with a
    warning: the array is then its own monitor) where there is no ``[monitor]`` and no
    monitor.csv. A file given on the command line (``override``) replaces it; its format is
    IAGA-2002 if its first line says so, else the contract's CSV. A ``[monitor]`` whose file is
    missing, or a monitor.csv that is a dangling symbolic link, is an InputError."""
    toml = d / "pass.toml"
    table = meta.get("monitor", {})
    fmt = table.get("format", "csv")
    path = _file(d, table, "monitor.csv")
    if override is not None:
        path = Path(override)
        fmt = "iaga2002" if _looks_iaga(path) else "csv"
    if path.is_symlink() and not path.exists():
        raise InputError(f"a symbolic link to {os.readlink(path)}, which does not exist", path)
    if override is None and "monitor" not in meta and not path.exists():
        warnings.warn(
            f"{d}: no monitor.csv: the geomagnetic fluctuation is estimated from the array "
            "itself, as its own monitor, where it has sensors enough (give monitor.csv, "
            "[monitor] in pass.toml or --monitor)",
            stacklevel=3,
        )
        return None
    if fmt == "csv":
        series = read_monitor(path)
    elif fmt == "iaga2002":
        series = Series(
            *read_iaga2002(
                path,
                _origin(meta, toml, path.name),
                baseline_min=table.get("declination_baseline_min"),
            )
        )
        bad, dev = spikes(series.b_nT)
        if bad.any():
            warnings.warn(
                f"{path}: {bad.sum()} monitor reading(s) off by up to {dev[bad].max():.4g} nT "
                f"from their neighbours (spikes), first at {series.time_s[bad][0]:.1f} s: left out",
                stacklevel=3,
            )
            series = Series(series.time_s[~bad], series.b_nT[~bad])
    else:
        raise InputError(f"[monitor] format = {fmt!r}: arraycal reads 'csv' or 'iaga2002'", toml)
    return Series(series.time_s + time_offsets(meta, toml)["monitor"], series.b_nT, path)


def _looks_iaga(path):
    try:
        with open(path, encoding="ascii", errors="replace") as f:
            return "IAGA-2002" in f.readline()
    except OSError:
        return False
