"""Navigation from an NMEA 0183 log (``[nav] format = "nmea"``), parsed with pynmea2.

One sentence a line, as a boat's logger writes the GNSS receiver's and the attitude sensor's
serial output; anything before the ``$`` (a logger's own time stamp) is ignored, as are
sentences arraycal does not use (GSV, VTG, ...). A sentence whose checksum is wrong, or that
pynmea2 cannot parse, is left out and counted in one warning naming the file and the first such
line.

What is used:

- ``GGA``: UTC time of day, latitude, longitude, fix quality and the height, as the antenna's
  height above the geoid plus the geoid separation (the WGS84 ellipsoidal height arraycal needs).
  A GGA without the separation is refused unless ``geoid_separation_m`` is given. Quality 0
  (no fix) is left out; the others are named as for RTKLIB (4 ``fix``, 5 ``float``, 2 ``dgps``,
  1 and 3 ``single``, 6 ``estimated``, 7 ``manual``, 8 ``simulation``) for ``drop_quality``.
- ``RMC``: the date (and, in a log without GGA, the positions: status ``V`` left out; height
  then unknown, returned as NaN). ``ZDA``: the date.
- ``HDT`` and ``THS``: true heading. They carry no time: each takes the time of the last timed
  sentence before it (the receiver's burst); of several at one time the last is kept.
- ``PASHR``: time, true heading, roll and pitch (degrees; roll positive starboard down, pitch
  positive bow up, as Applanix's and Trimble's descriptions of the sentence give them and as
  arraycal's frames are defined).

Times: NMEA times are UTC time of day (no leap seconds to apply). The date comes from the first
RMC or ZDA; without one, from ``[time] origin_utc`` (the date that puts the first time nearest
to it). A time of day more than 12 h earlier than the one before is the next day (midnight
rollover). A later RMC/ZDA date that disagrees with the day so counted is refused.
"""

import math
import re
import warnings
from dataclasses import dataclass
from datetime import date, datetime, time, timedelta
from pathlib import Path

import numpy as np
import pynmea2

from ..errors import InputError

GGA_QUALITY = {
    1: "single",
    2: "dgps",
    3: "single",
    4: "fix",
    5: "float",
    6: "estimated",
    7: "manual",
    8: "simulation",
}
RMC_MODE = {
    "A": "single",
    "D": "dgps",
    "R": "fix",
    "F": "float",
    "E": "estimated",
    "M": "manual",
    "S": "simulation",
}
QUALITY_NAMES = tuple(dict.fromkeys(GGA_QUALITY.values()))

if "THS" not in pynmea2.TalkerSentence.sentence_types:

    class THS(pynmea2.TalkerSentence):
        """True heading and status (NMEA 0183 v4), which pynmea2 does not define."""

        fields = (("Heading", "heading", float), ("Mode", "mode"))


@dataclass
class NmeaNav:
    """Positions and attitude from one log; times in s since the origin (UTC)."""

    time_s: np.ndarray  # (n,) position epochs
    lat_deg: np.ndarray
    lon_deg: np.ndarray
    height_m: np.ndarray  # ellipsoidal; NaN where only RMC gave the position
    quality: np.ndarray  # names, as GGA_QUALITY
    heading_time_s: np.ndarray  # (m,) HDT/THS epochs, or PASHR's when there are none
    heading_deg: np.ndarray
    attitude_time_s: np.ndarray  # (k,) PASHR epochs (roll and pitch)
    roll_deg: np.ndarray
    pitch_deg: np.ndarray


def read_nmea(path, origin_utc, *, geoid_separation_m=None):
    """An ``NmeaNav`` from the NMEA log ``path``, times since ``origin_utc``; errors name the
    file and line (see the module docstring)."""
    path = Path(path)
    try:
        lines = path.read_text(encoding="ascii", errors="replace").splitlines()
    except FileNotFoundError:
        raise InputError("file not found", path) from None
    except OSError as err:
        raise InputError(f"cannot read: {err.strerror}", path) from None
    records, bad = [], []
    for k, ln in enumerate(lines, start=1):
        start = ln.find("$")
        if start < 0:
            if ln.strip():
                bad.append(k)
            continue
        try:
            msg = pynmea2.parse(ln[start:].strip())
        except pynmea2.SentenceTypeError:
            continue
        except Exception:  # whatever pynmea2 makes of a garbled line
            bad.append(k)
            continue
        try:
            rec = _record(msg, geoid_separation_m, path, k)
        except InputError:
            raise
        except (ValueError, TypeError, AttributeError, ArithmeticError):
            bad.append(k)
            continue
        if rec is not None:
            records.append(rec)
    if bad:
        warnings.warn(
            f"{path}: {len(bad)} lines are not valid NMEA sentences (bad checksum or fields) "
            f"and were left out, the first on line {bad[0]}",
            stacklevel=3,
        )
    return _assemble(records, origin_utc, path)


def _record(msg, geoid_separation_m, path, k):
    """(kind, time of day or None, date or None, values, line) of one sentence, or None."""
    kind = type(msg).__name__
    tod = getattr(msg, "timestamp", None) if kind != "HDT" else None
    timed = kind in ("GGA", "RMC", "ZDA") or (kind == "ASHRATT" and msg.data[1] != "ATT")
    if timed and isinstance(tod, str) and tod.strip():  # (a time pynmea2 could not read)
        raise ValueError(f"not a time of day: {tod}")
    if isinstance(tod, time):
        tod = tod.hour * 3600 + tod.minute * 60 + tod.second + tod.microsecond / 1e6
    else:
        tod = None
    if kind == "GGA":
        if tod is None or not msg.gps_qual or not msg.lat or not msg.lon:
            return None
        sep = msg.geo_sep
        if sep in ("", None):
            if geoid_separation_m is None:
                raise InputError(
                    "GGA gives no geoid separation, so its height above the geoid cannot be "
                    "made ellipsoidal: give [nav] geoid_separation_m",
                    path,
                    k,
                )
            sep = geoid_separation_m
        if msg.altitude is None:
            return None
        quality = GGA_QUALITY.get(int(msg.gps_qual), "unknown")
        pos = (msg.latitude, msg.longitude, float(msg.altitude) + float(sep))
        return "GGA", tod, None, (*pos, quality), k
    if kind == "RMC":
        if tod is None:
            return None
        day = _date(msg.datestamp)
        if msg.status != "A" or not msg.lat or not msg.lon:
            return "DATE", tod, day, None, k
        quality = RMC_MODE.get(getattr(msg, "mode_indicator", "") or "A", "unknown")
        return "RMC", tod, day, (msg.latitude, msg.longitude, math.nan, quality), k
    if kind == "ZDA":
        return ("DATE", tod, _date(msg.datestamp), None, k) if tod is not None else None
    if kind == "HDT" and msg.heading is not None:
        return "HDG", None, None, (float(msg.heading),), k
    if kind == "THS" and msg.heading is not None and msg.mode != "V":
        return "HDG", None, None, (float(msg.heading),), k
    if kind == "ASH":  # a PASHR whose time has not 2-3 decimals: pynmea2 makes no ATT of it
        return _pashr(msg.data, k)
    if kind == "ASHRATT" and tod is not None and msg.roll is not None:
        heading = msg.true_heading if msg.true_heading is not None else math.nan
        return "ATT", tod, None, (float(heading), float(msg.roll), float(msg.pitch)), k
    return None


def _pashr(data, k):
    """The ATT record of a PASHR sentence's fields (``R``, time ``hhmmss[.s...]``, heading,
    ``T``, roll, pitch, ...), or None where it is another PASHR message."""
    if len(data) < 6 or not re.fullmatch(r"\d{6}(\.\d+)?", data[1]):
        return None
    s = data[1]
    if int(s[:2]) > 23 or int(s[2:4]) > 59 or float(s[4:]) >= 60:
        raise ValueError(f"not a time of day: {s}")
    tod = int(s[:2]) * 3600 + int(s[2:4]) * 60 + float(s[4:])
    heading = float(data[2]) if data[2] else math.nan
    return "ATT", tod, None, (heading, float(data[4]), float(data[5])), k


def _date(value):
    if not isinstance(value, date):
        raise ValueError(f"not a date: {value!r}")
    return value


def _assemble(records, origin, path):
    timed = [r for r in records if r[1] is not None]
    if not timed:
        raise InputError("no timed GGA, RMC or PASHR sentences: not an NMEA navigation log", path)
    # count days by midnight rollovers, then anchor on the first explicit date (or the origin)
    days, day, last = [], 0, None
    for r in records:
        if r[1] is not None:
            if last is not None and r[1] < last - 43200:
                day += 1
            last = r[1]
        days.append(day)
    dated = next(((r, d) for r, d in zip(records, days) if r[2] is not None), None)
    if dated is not None:
        base = datetime.combine(dated[0][2], time()) - timedelta(days=dated[1])
    else:
        first = timed[0][1]
        base = min(
            (datetime.combine(origin.date(), time()) + timedelta(days=j) for j in (-1, 0, 1)),
            key=lambda b: abs((b + timedelta(seconds=first) - origin).total_seconds()),
        )
    for r, d in zip(records, days):
        if r[2] is not None and r[2] != (base + timedelta(days=d)).date():
            raise InputError(
                f"date {r[2]} disagrees with the day counted from the times before it "
                f"({(base + timedelta(days=d)).date()}): a gap of more than 12 hours?",
                path,
                r[4],
            )
    t0 = (base - origin).total_seconds()
    stamp, streams = None, {"GGA": [], "RMC": [], "HDG": [], "ATT": []}
    for r, d in zip(records, days):
        if r[1] is not None:
            stamp = t0 + d * 86400.0 + r[1]
        if r[0] in streams and stamp is not None:
            streams[r[0]].append((stamp, r[3], r[4]))
    fixes = streams["GGA"] or streams["RMC"]
    if not fixes:
        raise InputError("no valid GGA or RMC positions", path)
    t, vals = _increasing(fixes, path, "positions", last_wins=False)
    th, hdg = _increasing(streams["HDG"], path, "headings", last_wins=True)
    ta, att = _increasing(streams["ATT"], path, "PASHR attitudes", last_wins=False)
    if not th.size and ta.size:
        keep = np.isfinite(att[:, 0].astype(float))
        th, hdg = ta[keep], att[keep, :1]
    return NmeaNav(
        t,
        vals[:, 0].astype(float),
        vals[:, 1].astype(float),
        vals[:, 2].astype(float),
        vals[:, 3].astype(str),
        th,
        hdg[:, 0].astype(float) if th.size else np.empty(0),
        ta,
        att[:, 1].astype(float) if ta.size else np.empty(0),
        att[:, 2].astype(float) if ta.size else np.empty(0),
    )


def _increasing(items, path, what, last_wins):
    """Times (n,) and values (n, m) of a stream; equal times keep the last when ``last_wins``,
    else, like times that go back, are refused naming the line."""
    if not items:
        return np.empty(0), np.empty((0, 4), dtype=object)
    if last_wins:
        items = list({t: (t, v, k) for t, v, k in items}.values())
    for (t1, _, _), (t2, _, k) in zip(items, items[1:]):
        if t2 <= t1:
            raise InputError(f"{what}: time {t2:.3f} s does not increase", path, k)
    return np.array([t for t, _, _ in items]), np.array([v for _, v, _ in items], dtype=object)
