"""IAGA-2002, the observatory exchange format, for the monitor station.

Layout (https://www.ngdc.noaa.gov/IAGA/vdat/IAGA2002/iaga2002format.html): header records of
70 characters ending in ``|`` (``Format``, ``Source of Data``, ``Station Name``, ``IAGA Code``,
``Reported`` (the elements, such as XYZF or HDZF), ``Data Interval Type``, ...), comment
records starting `` #``, then the column header ``DATE TIME DOY <code><element> x4 |`` and one
record per sample: ``YYYY-MM-DD hh:mm:ss.sss DDD v1 v2 v3 v4``, UT. 99999.00 marks a missing
value and 88888.00 an element not recorded; those samples are left out.

Elements: X north, Y east, Z down (nT); H horizontal intensity (nT), D declination (minutes of
arc, east positive); F total (ignored). They are mapped to the contract's east, north, up:
``be = Y, bn = X, bu = -Z`` with ``X = H cos D, Y = H sin D``.
"""

from datetime import datetime, timedelta

import numpy as np

from ..errors import InputError
from .atomic import write_text

MISSING = (99999.0, 88888.0)


def parse_utc(text, where=None):
    """An ISO 8601 UT time (``2024-03-01T00:00:00``, optional fraction, optional Z)."""
    try:
        return datetime.fromisoformat(str(text).replace("Z", "").replace(" ", "T"))
    except ValueError:
        raise InputError(f"not an ISO 8601 UTC time: {text!r}", where) from None


def read_iaga2002(path, origin_utc):
    """Monitor samples from an IAGA-2002 file: time_s (n,) since ``origin_utc`` (datetime) and
    the field (n, 3) nT east, north, up. Errors name the file and line."""
    try:
        text = open(path, encoding="ascii", errors="strict").read()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except UnicodeDecodeError as err:
        raise InputError(f"not ASCII text ({err.reason} at byte {err.start})", path) from None
    lines = text.splitlines()
    head = next((i for i, ln in enumerate(lines) if ln.startswith("DATE")), None)
    if head is None:
        raise InputError("no 'DATE TIME DOY ...' column header: not an IAGA-2002 file", path)
    names = lines[head].replace("|", " ").split()
    if len(names) < 6 or names[:3] != ["DATE", "TIME", "DOY"]:
        raise InputError("column header is not 'DATE TIME DOY' and the elements", path, head + 1)
    elements = "".join(n[-1] for n in names[3:])
    if not ({"X", "Y", "Z"} <= set(elements) or {"H", "D", "Z"} <= set(elements)):
        raise InputError(
            f"elements {elements!r}: arraycal reads XYZ or HDZ (with F or G)", path, head + 1
        )
    times, values, where = [], [], []
    for k, ln in enumerate(lines[head + 1 :], start=head + 2):
        if not ln.strip():
            continue
        parts = ln.split()
        if len(parts) != 3 + len(elements):
            raise InputError(f"{len(parts)} fields, expected {3 + len(elements)}", path, k)
        try:
            t = datetime.fromisoformat(f"{parts[0]}T{parts[1]}")
            v = [float(x) for x in parts[3:]]
        except ValueError:
            raise InputError(f"not a date, time and numbers: {ln.strip()!r}", path, k) from None
        times.append((t - origin_utc).total_seconds())
        values.append(v)
        where.append(k)
    if not times:
        raise InputError("no data records after the column header", path)
    times, values = np.array(times), np.array(values)
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        raise InputError("times do not increase", path, where[int(bad[0]) + 1])
    col = {e: values[:, i] for i, e in enumerate(elements)}
    keep = np.all([~np.isin(col[e], MISSING) for e in elements if e in "XYZHD"], axis=0)
    if not keep.any():
        raise InputError("every record has a missing value (99999 or 88888)", path)
    if "X" in col:
        north, east = col["X"], col["Y"]
    else:
        d = np.radians(col["D"] / 60.0)
        north, east = col["H"] * np.cos(d), col["H"] * np.sin(d)
    enu = np.column_stack([east, north, -col["Z"]])
    return times[keep], enu[keep]


def write_iaga2002(path, time_s, b_nT, *, origin_utc, code="ARC", elements="XYZ"):
    """Write monitor samples (times since ``origin_utc``, ENU nT (n, 3)) as IAGA-2002 with the
    elements XYZ (plus F) or HDZ (plus F); NaN values are written as 99999.00."""
    time_s = np.asarray(time_s, float)
    e, n, u = np.asarray(b_nT, float).T
    if elements == "XYZ":
        cols = [n, e, -u]
    elif elements == "HDZ":
        cols = [np.hypot(n, e), np.degrees(np.arctan2(e, n)) * 60.0, -u]
    else:
        raise ValueError("elements must be 'XYZ' or 'HDZ'")
    cols.append(np.sqrt(e**2 + n**2 + u**2))

    def record(label, value):
        return f" {label:<23}{value:<44}|"

    step = float(np.median(np.diff(time_s))) if time_s.size > 1 else 1.0
    out = [
        record("Format", "IAGA-2002"),
        record("Source of Data", "arraycal"),
        record("Station Name", "arraycal monitor"),
        record("IAGA Code", code),
        record("Reported", elements + "F"),
        record("Data Interval Type", f"{step:g}-second"),
        record("Data Type", "variation"),
        " # written by arraycal (for tests and examples)" + " " * 22 + "|",
        "DATE       TIME         DOY     " + "".join(f"{code}{c:<7}" for c in elements + "F") + "|",
    ]
    for k, t in enumerate(time_s):
        when = origin_utc + timedelta(milliseconds=round(float(t) * 1000))
        vals = [c[k] for c in cols]
        vals = ["  99999.00" if not np.isfinite(v) else f"{v:10.2f}" for v in vals]
        out.append(
            f"{when:%Y-%m-%d %H:%M:%S}.{when.microsecond // 1000:03d} "
            f"{when.timetuple().tm_yday:03d}    " + "".join(vals)
        )
    write_text(path, "\n".join(out) + "\n")
