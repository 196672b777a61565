"""Navigation from RTKLIB's solution files (``.pos``, as ``rnx2rtkp`` and ``rtkpost`` write
them) joined with an attitude log.

A .pos file has header lines starting ``%``; the last of them names the columns, for example::

    %  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m) ...
    2024/03/01 10:00:00.000   54.330000000   10.170000000    41.2000   1   9   0.0040 ...

Time is ``yyyy/mm/dd hh:mm:ss.sss`` (or ``yyyy/mm/dd hh:mm:ss``, as RTKLIB writes it with
``out-timendec = 0``) or GPS ``week tow``, in the time system the column header names: ``GPST``
(RTKLIB's default, ``out-timesys = gpst``), ``UTC`` (``out-timesys = utc``) or ``JST``. With
``to_utc`` (what pass.toml's ``[time] gpst_to_utc`` sets, true unless it says false) GPST is
turned into UTC with the leap seconds of each epoch's date (``arraycal.io.leapseconds``: 16 s
from 2012-07-01, 17 s from 2015-07-01, 18 s from 2017-01-01) and JST by 9 h; UTC is taken as
written. Positions are ``latitude(deg) longitude(deg) height(m)`` (WGS84
ellipsoidal) or ``x-ecef(m) y-ecef(m) z-ecef(m)``. ``Q`` is the solution quality: 1 fix,
2 float, 3 sbas, 4 dgps, 5 single, 6 ppp.

The attitude log is a CSV file (contract rules): ``time_s`` (survey clock, before its declared
offset), ``heading_deg``, ``pitch_deg``, ``roll_deg`` and ``current_A`` (the coil current, which
the GNSS receiver does not know).
"""

import warnings
from datetime import datetime, timedelta
from pathlib import Path

import numpy as np
import pymap3d

from ..errors import InputError
from .atomic import write_text
from .csvfile import read_table
from .leapseconds import gpst_minus_utc_s, warn_if_late

SYSTEMS = ("GPST", "UTC", "JST")
JST_MINUS_UTC_S = 9 * 3600
QUALITY = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp"}
GPS_EPOCH = datetime(1980, 1, 6)
ATTITUDE_COLUMNS = ("time_s", "heading_deg", "pitch_deg", "roll_deg", "current_A")


def read_pos(path, origin, *, to_utc=False, info=None):
    """(time_s since ``origin`` (datetime), lat_deg, lon_deg, height_m, quality Q) arrays from an
    RTKLIB .pos file; errors name the file and line. Times stay in the file's time system unless
    ``to_utc`` (then ``origin`` is UTC). ``info`` (a dict), if given, receives ``system`` (the
    header's time system), ``shift_s`` (the set of whole seconds subtracted) and ``geoid_line``
    (the header line saying the heights are above the geoid, RTKLIB's ``out-height =
    geodetic``; else None). Files of several runs joined, each with its header, are read
    whole (their column headers must agree)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
        lines = text.splitlines()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text ({err.reason} at byte {err.start})", path) from None
    header = [i for i, ln in enumerate(lines) if ln.startswith("%")]
    if not header:
        raise InputError("no '%' header lines: not an RTKLIB .pos file", path)
    # the column header of each run's block (files of several runs joined: every block read)
    columns = [i for i in header if (lines[i].lstrip("%").split() or [""])[0] in SYSTEMS]
    first = columns[0] if columns else header[-1]
    names = lines[first].lstrip("%").split()
    if not names or names[0] not in SYSTEMS:
        raise InputError(
            f"last header line names no time system (GPST, UTC or JST): {names[:1]}",
            path,
            first + 1,
        )
    other = next((i for i in columns if lines[i].lstrip("%").split() != names), None)
    if other is not None:
        raise InputError(
            f"this header names other columns than line {first + 1}'s: join only .pos files "
            "written with the same settings",
            path,
            other + 1,
        )
    heights = [i for i in header if "height=" in lines[i]]
    kinds = [lines[i].split("height=")[1].split(",")[0].strip() for i in heights]
    if len(set(kinds)) > 1:
        raise InputError(
            f"this header's heights are {kinds[-1]}, line {heights[0] + 1}'s {kinds[0]}: join "
            "only .pos files written with the same settings",
            path,
            heights[-1] + 1,
        )
    geoid = heights[-1] + 1 if kinds and "geodetic" in kinds[-1] else None  # above the geoid
    system = names[0]
    if "latitude(deg)" in names:
        pos_cols, ecef = ("latitude(deg)", "longitude(deg)", "height(m)"), False
    elif "x-ecef(m)" in names:
        pos_cols, ecef = ("x-ecef(m)", "y-ecef(m)", "z-ecef(m)"), True
    else:
        raise InputError(
            "positions must be latitude(deg) longitude(deg) height(m) or x/y/z-ecef(m)",
            path,
            first + 1,
        )
    if "Q" not in names:
        raise InputError("no Q (solution quality) column", path, first + 1)
    # the time takes two fields (date and time, or week and tow); names has one for it
    idx = {n: names.index(n) + 1 for n in (*pos_cols, "Q")}
    times, pos, quality, where, shifts = [], [], [], [], set()
    for k, ln in enumerate(lines[first + 1 :], start=first + 2):
        if not ln.strip() or ln.startswith("%"):
            continue
        f = ln.split()
        if len(f) < len(names) + 1:
            if k == len(lines) and not text.endswith(("\n", "\r")):  # a file still written
                warnings.warn(
                    f"{path}, line {k}: the last line has no line end and only {len(f)} fields "
                    "(the file was copied while being written?): left out",
                    stacklevel=2,
                )
                break
            raise InputError(f"{len(f)} fields, expected {len(names) + 1}", path, k)
        try:
            t = _epoch(f[0], f[1])
            p = [float(f[idx[c]]) for c in pos_cols]
            q = int(f[idx["Q"]])
        except (ValueError, OverflowError):
            raise InputError(f"not a time, position and quality: {ln.strip()!r}", path, k) from None
        if to_utc and system != "UTC":
            try:
                shift = gpst_minus_utc_s(t) if system == "GPST" else JST_MINUS_UTC_S
            except ValueError as err:
                raise InputError(str(err), path, k) from None
            t -= timedelta(seconds=shift)
            shifts.add(shift)
        times.append((t - origin).total_seconds())
        pos.append(p)
        quality.append(q)
        where.append(k)
    if not times:
        raise InputError("no solution records after the header", path)
    times, pos = np.array(times), np.array(pos)
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        raise InputError("times do not increase", path, where[int(bad[0]) + 1])
    if ecef:
        lat, lon, h = pymap3d.ecef2geodetic(pos[:, 0], pos[:, 1], pos[:, 2])
        pos = np.column_stack([lat, lon, h])
    if to_utc and system == "GPST":
        warn_if_late(origin + timedelta(seconds=float(times[-1])))
    if info is not None:
        info.update(system=system, shift_s=shifts, geoid_line=None if ecef else geoid)
    return times, pos[:, 0], pos[:, 1], pos[:, 2], np.array(quality)


def _epoch(a, b):
    """A .pos epoch from its two fields: ``yyyy/mm/dd hh:mm:ss[.sss]`` or ``week tow``."""
    if "/" in a:
        return datetime.strptime(
            f"{a} {b}", "%Y/%m/%d %H:%M:%S.%f" if "." in b else "%Y/%m/%d %H:%M:%S"
        )
    return GPS_EPOCH + timedelta(weeks=int(a), seconds=float(b))


def read_attitude(path):
    """The attitude log: time_s (n,), attitude (n, 3) rad, current_A (n,)."""
    t = read_table(path, ATTITUDE_COLUMNS)
    time = t.number("time_s")
    bad = np.flatnonzero(np.diff(time) <= 0)
    if bad.size:
        raise InputError("time_s does not increase", path, int(t.lines[bad[0] + 1]), "time_s")
    att = np.radians(t.numbers(ATTITUDE_COLUMNS[1:4]))
    return time, att, t.number("current_A")


def write_pos(path, time_s, *, lat_deg, lon_deg, height_m, quality, origin, system="GPST"):
    """An RTKLIB-style .pos file (date-time form) for tests and examples."""
    out = [
        "% program   : arraycal (RTKLIB .pos layout, for tests and examples)",
        f"% {system:<22}latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m)   sde(m)   "
        "sdu(m)  sdne(m)  sdeu(m)  sdun(m) age(s)  ratio",
    ]
    for t, a, b, h, q in zip(time_s, lat_deg, lon_deg, height_m, quality):
        when = origin + timedelta(milliseconds=round(float(t) * 1000))
        out.append(
            f"{when:%Y/%m/%d %H:%M:%S}.{when.microsecond // 1000:03d} {a:14.9f} {b:14.9f} "
            f"{h:10.4f} {int(q):3d} {9:3d} {0.004:8.4f} {0.004:8.4f} {0.008:8.4f} "
            f"{0.0:8.4f} {0.0:8.4f} {0.0:8.4f} {0.0:6.2f} {999.9:6.1f}"
        )
    write_text(path, "\n".join(out) + "\n")
