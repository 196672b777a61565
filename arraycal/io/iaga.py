"""IAGA-2002, the observatory exchange format, for the monitor station.

Layout (the IAGA-2002 specification, as observatories and INTERMAGNET publish it): header
records of 70 characters ending in ``|`` (``Format``, ``Source of Data``, ``Station Name``,
``IAGA Code``, ``Reported`` (the elements, such as XYZF, HDZF or HEZF), ``Data Interval Type``,
``Data Type`` (variation, provisional, quasi-definitive, definitive, ...)), comment records
starting `` #``, then the column header ``DATE TIME DOY <code><element> x4 |`` and one record
per sample: ``YYYY-MM-DD hh:mm:ss.sss DDD v1 v2 v3 v4``, UT. 99999.00 marks a missing value and
88888.00 an element not recorded; those samples are left out.

Elements and how they become the contract's east, north, up (``be, bn, bu``; ``bu = -Z``):

- ``XYZ``: X north, Y east, Z down (nT), geographic: ``bn = X, be = Y``.
- ``HDZ`` with D absolute (definitive and the like): H the horizontal intensity (nT), D the
  declination (minutes of arc, east positive): ``bn = H cos D, be = H sin D``.
- ``HDZ`` of a *variation* file and ``HEZ``: the observatory's own frame, as USGS writes its
  variation data. H is the component along the baseline meridian, whose declination is the
  header comment ``# DECBAS 5527`` (tenths of minutes of arc, east: 552.7'); E (nT) is the
  component across it (to the east), and D = atan2(E, H) the angle from it (minutes), so
  ``E = H tan D``. Then ``bn = H cos D0 - E sin D0, be = H sin D0 + E cos D0`` with D0 the
  baseline. A variation file giving D without a ``# DECBAS`` comment, or any HEZ file without
  one, is refused (InputError naming the file) unless pass.toml declares the baseline:
  ``[monitor] declination_baseline_min = 552.7`` (minutes of arc), or ``= "absolute"`` when the
  file's D is the full declination (H then the horizontal intensity; for HEZ, a baseline of 0).
  A baseline declared in pass.toml and a ``# DECBAS`` in the file that differ are refused.
  DECBAS in a file whose Data Type is not variation is ignored for HDZ (D is absolute there).

Times of interval values: a value is placed at the instant the header's ``Data Interval Type``
says its data are centred on. The window in parentheses (``mm:ss-mm:ss`` for minute values,
``mm-mm`` or ``mm:ss-mm:ss`` for hour values) is counted from the start of the stamped minute
(hour), or from the start of the one before when the window ends past a whole minute (hour):
``filtered 1-minute (00:15-01:45)`` and ``1-minute (00:30-01:29)`` (INTERMAGNET's filters
centred on the minute) leave each value at its stamp; ``average 1-minute (00:00-00:59)`` (a
mean over the minute that starts at the stamp) moves it 30 s later, to the middle of its
minute; ``1-hour (00-59)`` puts an hourly mean at half past. The centre is rounded half up to
the whole second (minute for ``mm-mm`` windows). Without a window (``1-second``,
``1-minute``) values stay at their stamps. ``info`` (below) reports the shift applied.
"""

import math
import re
import warnings
from datetime import UTC, datetime, timedelta
from pathlib import Path

import numpy as np

from ..errors import InputError
from .atomic import write_text

MISSING = (99999.0, 88888.0)
ELEMENT_SETS = ("XYZ", "HDZ", "HEZ")
_KEY_VALUE = re.compile(r"^\s*([A-Za-z][A-Za-z ]*?)\s{2,}(.*?)\s*\|?\s*$")
_DECBAS = re.compile(r"^\s*#\s*DECBAS\s+([-+]?\d+(?:\.\d*)?)", re.IGNORECASE)
_INTERVAL = re.compile(r"(\d+)\s*-?\s*(second|minute|hour)", re.IGNORECASE)
_WINDOW_MMSS = re.compile(r"\(\s*(\d{1,2}):(\d{2})\s*-\s*(\d{1,2}):(\d{2})\s*\)")
_WINDOW_MM = re.compile(r"\(\s*(\d{1,2})\s*-\s*(\d{1,2})\s*\)")


def parse_utc(text, where=None):
    """An ISO 8601 UT time (``2024-03-01T00:00:00``, optional fraction, optional Z or offset
    from UTC), or a TOML date-time: a naive datetime in UTC."""
    try:
        when = datetime.fromisoformat(str(text).replace("Z", "+00:00").replace(" ", "T"))
    except ValueError:
        raise InputError(f"not an ISO 8601 UTC time: {text!r}", where) from None
    # with an offset (+02:00, or TOML's own date-time with Z): the same instant in UTC
    return when if when.tzinfo is None else when.astimezone(UTC).replace(tzinfo=None)


def _text(data):
    """An IAGA-2002 file's text: ASCII by the format, but UTF-8 or else Latin-1 (every byte a
    letter) read too: only the header's free text may hold such letters, the data are numbers."""
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")


def read_iaga2002(path, origin_utc, *, baseline_min=None, info=None):
    """Monitor samples from an IAGA-2002 file: time_s (n,) since ``origin_utc`` (datetime) and
    the field (n, 3) nT east, north, up (see the module docstring for elements, DECBAS and the
    placing of interval values). ``baseline_min`` is pass.toml's declared baseline declination
    (minutes of arc, or ``"absolute"``), used where the file gives none. ``info`` (a dict), if
    given, receives ``data_type``, ``interval``, ``baseline_min`` (as used, or None) and
    ``shift_s`` (seconds added to the stamps). Errors name the file and line."""
    path = Path(path)
    try:  # ASCII by the format; a station name in another alphabet's letters is read too
        text = _text(path.read_bytes())
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", path) from None
    lines = text.splitlines()
    head = next((i for i, ln in enumerate(lines) if ln.startswith("DATE")), None)
    if head is None:
        raise InputError("no 'DATE TIME DOY ...' column header: not an IAGA-2002 file", path)
    header, decbas = _header(lines[:head])
    names = lines[head].replace("|", " ").split()
    if len(names) < 6 or names[:3] != ["DATE", "TIME", "DOY"]:
        raise InputError("column header is not 'DATE TIME DOY' and the elements", path, head + 1)
    elements = "".join(n[-1] for n in names[3:])
    kind = next((s for s in ELEMENT_SETS if set(s) <= set(elements)), None)
    if kind is None:
        raise InputError(
            f"elements {elements!r}: arraycal reads XYZ, HDZ or HEZ (with F or G)", path, head + 1
        )
    stamps, values, where = [], [], []
    for k, ln in enumerate(lines[head + 1 :], start=head + 2):
        if not ln.strip():
            continue
        parts = ln.split()
        if len(parts) != 3 + len(elements):
            raise InputError(f"{len(parts)} fields, expected {3 + len(elements)}", path, k)
        try:
            stamps.append(datetime.fromisoformat(f"{parts[0]}T{parts[1]}"))
            values.append([float(x) for x in parts[3:]])
        except ValueError:
            raise InputError(f"not a date, time and numbers: {ln.strip()!r}", path, k) from None
        where.append(k)
    if not stamps:
        raise InputError("no data records after the column header", path)
    interval = header.get("data interval type", "")
    shift = _interval_shift(interval, path)
    times = np.array([(_placed(t, shift) - origin_utc).total_seconds() for t in stamps])
    values = np.array(values)
    bad = np.flatnonzero(np.diff(times) <= 0)
    if bad.size:
        raise InputError("times do not increase", path, where[int(bad[0]) + 1])
    col = {e: values[:, i] for i, e in enumerate(elements)}
    keep = np.all([~np.isin(col[e], MISSING) for e in kind], axis=0)
    if not keep.any():
        raise InputError("every record has a missing value (99999 or 88888)", path)
    data_type = header.get("data type", "")
    base = _baseline(kind, data_type, decbas, declared=baseline_min, path=path)
    if kind == "XYZ":
        north, east = col["X"], col["Y"]
    elif base is None:  # HDZ, D the full declination
        d = np.radians(col["D"] / 60.0)
        north, east = col["H"] * np.cos(d), col["H"] * np.sin(d)
    else:  # the observatory frame: H along the baseline meridian, E across it
        h = col["H"]
        e = col["E"] if kind == "HEZ" else h * np.tan(np.radians(col["D"] / 60.0))
        d0 = math.radians(base / 60.0)
        north, east = h * math.cos(d0) - e * math.sin(d0), h * math.sin(d0) + e * math.cos(d0)
    enu = np.column_stack([east, north, -col["Z"]])
    if info is not None:
        info.update(
            data_type=data_type,
            interval=interval,
            baseline_min=base,
            shift_s=sorted({(_placed(t, shift) - t).total_seconds() for t in stamps}),
        )
    return times[keep], enu[keep]


def _header(lines):
    """Header records as a dict (keys lower case) and the DECBAS comment (or None)."""
    out, decbas = {}, None
    for ln in lines:
        m = _DECBAS.match(ln)
        if m:
            decbas = float(m.group(1))
            continue
        if ln.lstrip().startswith("#"):
            continue
        m = _KEY_VALUE.match(ln)
        if m:
            out[" ".join(m.group(1).lower().split())] = m.group(2).strip()
    return out, decbas


def _baseline(kind, data_type, decbas, *, declared, path):
    """The baseline declination (minutes of arc) of the observatory frame, or None where D is
    absolute (and for XYZ)."""
    if declared is not None and declared != "absolute":
        if isinstance(declared, bool) or not isinstance(declared, int | float):
            raise InputError(
                "[monitor] declination_baseline_min must be minutes of arc or 'absolute', "
                f"got {declared!r}",
                path,
            )
    if kind == "XYZ":
        return None
    variation = "variation" in data_type.lower()
    from_file = decbas / 10.0 if decbas is not None and (variation or kind == "HEZ") else None
    if from_file is not None and declared is not None:
        if declared == "absolute" or abs(float(declared) - from_file) > 0.05:
            raise InputError(
                f"the file gives '# DECBAS {decbas:g}' ({from_file:g} minutes of arc) but "
                f"pass.toml declares declination_baseline_min = {declared!r}",
                path,
            )
    if from_file is not None:
        return from_file
    if declared == "absolute":
        return 0.0 if kind == "HEZ" else None
    if declared is not None:
        return float(declared)
    if kind == "HEZ" or variation:
        what = "E (across the baseline meridian)" if kind == "HEZ" else "D"
        raise InputError(
            f"{'HEZ' if kind == 'HEZ' else 'variation HDZ'} data give {what} relative to a "
            "baseline declination the file does not state (no '# DECBAS' comment): declare it "
            "as [monitor] declination_baseline_min (minutes of arc, east) in pass.toml, or "
            "'absolute' if D is the full declination",
            path,
        )
    return None


def _interval_shift(interval, path):
    """(unit_s, centre_s, before) of the header's Data Interval Type, or None (no shift)."""
    m = _INTERVAL.search(interval)
    if not m or "(" not in interval:
        return None
    unit = {"second": 1, "minute": 60, "hour": 3600}[m.group(2).lower()] * int(m.group(1))
    if unit not in (60, 3600):
        return None
    w = _WINDOW_MMSS.search(interval)
    if w:
        a = int(w.group(1)) * 60 + int(w.group(2))
        b = int(w.group(3)) * 60 + int(w.group(4))
        grain = 1
    else:
        w = _WINDOW_MM.search(interval) if unit == 3600 else None
        if w is None:
            warnings.warn(
                f"{path}: Data Interval Type {interval!r}: window not understood, values "
                "kept at their stamps",
                stacklevel=4,
            )
            return None
        a, b, grain = int(w.group(1)) * 60, int(w.group(2)) * 60, 60
    centre = math.floor((a + b) / 2 / grain + 0.5) * grain
    return unit, centre, b >= unit


def _placed(stamp, shift):
    if shift is None:
        return stamp
    unit, centre, before = shift
    start = stamp.replace(second=0, microsecond=0)
    if unit == 3600:
        start = start.replace(minute=0)
    return start + timedelta(seconds=centre - (unit if before else 0))


def write_iaga2002(path, time_s, b_nT, *, origin_utc, code="ARC", elements="XYZ", decbas=None):
    """Write monitor samples (times since ``origin_utc``, ENU nT (n, 3)) as IAGA-2002 with the
    elements XYZ, HDZ or HEZ (plus F); NaN values are written as 99999.00. With ``decbas``
    (tenths of minutes of arc, needed for HEZ) HDZ and HEZ are written in the observatory frame
    of that baseline, with a ``# DECBAS`` comment, as USGS writes variation data (Data Type
    ``variation``); HDZ without it gives D absolute (Data Type ``provisional``)."""
    time_s = np.asarray(time_s, float)
    e, n, u = np.asarray(b_nT, float).T
    if elements == "HEZ" and decbas is None:
        raise ValueError("HEZ needs decbas")
    if decbas is not None:
        d0 = math.radians(decbas / 600.0)
        n, e = n * math.cos(d0) + e * math.sin(d0), e * math.cos(d0) - n * math.sin(d0)
    if elements == "XYZ":
        cols = [n, e, -u]
    elif elements == "HDZ" and decbas is not None:
        cols = [n, np.degrees(np.arctan2(e, n)) * 60.0, -u]
    elif elements == "HDZ":
        cols = [np.hypot(n, e), np.degrees(np.arctan2(e, n)) * 60.0, -u]
    elif elements == "HEZ":
        cols = [n, e, -u]
    else:
        raise ValueError("elements must be 'XYZ', 'HDZ' or 'HEZ'")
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
        # D absolute (HDZ without a baseline) is what non-variation data types mean
        record("Data Type", "provisional" if elements == "HDZ" and decbas is None else "variation"),
    ]
    if decbas is not None:
        out.append(record("# DECBAS", f"{decbas:g}"))
    out += [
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
