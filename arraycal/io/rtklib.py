"""Navigation from RTKLIB's solution files (``.pos``, as ``rnx2rtkp`` and ``rtkpost`` write
them) joined with an attitude log.

A .pos file has header lines starting ``%``; the last of them names the columns, for example::

    %  GPST                  latitude(deg) longitude(deg)  height(m)   Q  ns   sdn(m) ...
    2024/03/01 10:00:00.000   54.330000000   10.170000000    41.2000   1   9   0.0040 ...

Time is ``yyyy/mm/dd hh:mm:ss.sss`` or GPS ``week tow``, in the time system the header names
(GPST, UTC or JST); it is taken as written, and pass.toml's ``[time] offset_s.nav`` converts it
to the survey clock (GPST runs 18 s ahead of UTC since 2017: ``offset_s.nav = -18.0`` when the
survey clock is UTC). Positions are ``latitude(deg) longitude(deg) height(m)`` (WGS84
ellipsoidal) or ``x-ecef(m) y-ecef(m) z-ecef(m)``. ``Q`` is the solution quality: 1 fix,
2 float, 3 sbas, 4 dgps, 5 single, 6 ppp.

The attitude log is a CSV file (contract rules): ``time_s`` (survey clock, before its declared
offset), ``heading_deg``, ``pitch_deg``, ``roll_deg`` and ``current_A`` (the coil current, which
the GNSS receiver does not know).
"""

from datetime import datetime, timedelta

import numpy as np
import pymap3d

from ..errors import InputError
from .atomic import write_text
from .csvfile import read_table

QUALITY = {1: "fix", 2: "float", 3: "sbas", 4: "dgps", 5: "single", 6: "ppp"}
GPS_EPOCH = datetime(1980, 1, 6)
ATTITUDE_COLUMNS = ("time_s", "heading_deg", "pitch_deg", "roll_deg", "current_A")


def read_pos(path, origin):
    """(time_s since ``origin`` (datetime, same time system as the file), lat_deg, lon_deg,
    height_m, quality Q) arrays from an RTKLIB .pos file; errors name the file and line."""
    try:
        lines = open(path, encoding="utf-8").read().splitlines()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except UnicodeDecodeError as err:
        raise InputError(f"not UTF-8 text ({err.reason} at byte {err.start})", path) from None
    header = [i for i, ln in enumerate(lines) if ln.startswith("%")]
    if not header:
        raise InputError("no '%' header lines: not an RTKLIB .pos file", path)
    names = lines[header[-1]].lstrip("%").split()
    if not names or names[0] not in ("GPST", "UTC", "JST"):
        raise InputError(
            f"last header line names no time system (GPST, UTC or JST): {names[:1]}",
            path,
            header[-1] + 1,
        )
    if "latitude(deg)" in names:
        pos_cols, ecef = ("latitude(deg)", "longitude(deg)", "height(m)"), False
    elif "x-ecef(m)" in names:
        pos_cols, ecef = ("x-ecef(m)", "y-ecef(m)", "z-ecef(m)"), True
    else:
        raise InputError(
            "positions must be latitude(deg) longitude(deg) height(m) or x/y/z-ecef(m)",
            path,
            header[-1] + 1,
        )
    if "Q" not in names:
        raise InputError("no Q (solution quality) column", path, header[-1] + 1)
    # the time takes two fields (date and time, or week and tow); names has one for it
    idx = {n: names.index(n) + 1 for n in (*pos_cols, "Q")}
    times, pos, quality, where = [], [], [], []
    for k, ln in enumerate(lines[header[-1] + 1 :], start=header[-1] + 2):
        if not ln.strip() or ln.startswith("%"):
            continue
        f = ln.split()
        if len(f) < len(names) + 1:
            raise InputError(f"{len(f)} fields, expected {len(names) + 1}", path, k)
        try:
            if "/" in f[0]:
                t = datetime.strptime(f"{f[0]} {f[1]}", "%Y/%m/%d %H:%M:%S.%f")
            else:
                t = GPS_EPOCH + timedelta(weeks=int(f[0]), seconds=float(f[1]))
            p = [float(f[idx[c]]) for c in pos_cols]
            q = int(f[idx["Q"]])
        except ValueError:
            raise InputError(f"not a time, position and quality: {ln.strip()!r}", path, k) from None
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
    return times, pos[:, 0], pos[:, 1], pos[:, 2], np.array(quality)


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
