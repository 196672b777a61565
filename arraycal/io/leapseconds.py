"""GPS time (GPST) to UTC: the leap seconds between them, from the date.

GPST ran equal to UTC at the GPS epoch (1980-01-06 00:00:00 UTC) and has no leap seconds; UTC
has had one inserted (as 23:59:60) at the end of the days listed in ``LEAP_SECONDS``, so
``UTC = GPST - n`` with ``n`` the count of leap seconds inserted since 1980 (equivalently
``n = (TAI - UTC) - 19 s``). The table is IERS Bulletin C's, written out here so that arraycal
needs no network and no time library: 13 s from 1999-01-01, 14 s from 2006-01-01, 15 s from
2009-01-01, 16 s from 2012-07-01, 17 s from 2015-07-01, 18 s from 2017-01-01 (UTC dates).

No leap second has been inserted since the end of 2016; IERS announced none through the end of
``KNOWN_THROUGH``. For later dates arraycal still uses 18 s and warns once per call that the
table should be checked against the latest Bulletin C (or the offset given by hand).

Inside the leap second itself (the GPST second that UTC writes as 23:59:60) no UTC instant on a
seconds-since-origin clock exists; :func:`gpst_minus_utc_s` refuses it (``ValueError``), and the
readers turn that into an InputError naming the file and line.
"""

import warnings
from datetime import date, datetime, timedelta

# (first UTC day on which the count applies, GPST - UTC in seconds from then on)
LEAP_SECONDS = (
    (date(1981, 7, 1), 1),
    (date(1982, 7, 1), 2),
    (date(1983, 7, 1), 3),
    (date(1985, 7, 1), 4),
    (date(1988, 1, 1), 5),
    (date(1990, 1, 1), 6),
    (date(1991, 1, 1), 7),
    (date(1992, 7, 1), 8),
    (date(1993, 7, 1), 9),
    (date(1994, 7, 1), 10),
    (date(1996, 1, 1), 11),
    (date(1997, 7, 1), 12),
    (date(1999, 1, 1), 13),
    (date(2006, 1, 1), 14),
    (date(2009, 1, 1), 15),
    (date(2012, 7, 1), 16),
    (date(2015, 7, 1), 17),
    (date(2017, 1, 1), 18),
)
GPS_EPOCH = datetime(1980, 1, 6)
KNOWN_THROUGH = date(2025, 12, 31)


def gpst_minus_utc_s(gpst):
    """GPST - UTC in whole seconds at the GPST instant ``gpst`` (naive datetime).

    A count ``n`` starts at GPST ``midnight + n`` of its first UTC day (that instant is UTC
    midnight); the second before it is the leap second, refused with ``ValueError``.
    """
    if gpst < GPS_EPOCH:
        raise ValueError(f"{gpst:%Y-%m-%d %H:%M:%S} is before the GPS epoch (1980-01-06)")
    n = 0
    for day, count in LEAP_SECONDS:
        start = datetime(day.year, day.month, day.day) + timedelta(seconds=count)
        if gpst >= start:
            n = count
        elif gpst >= start - timedelta(seconds=1):
            raise ValueError(
                f"GPST {gpst:%Y-%m-%d %H:%M:%S.%f} falls in the leap second "
                f"{day - timedelta(days=1):%Y-%m-%d} 23:59:60 UTC, which has no place on a "
                "seconds-since-origin UTC clock: split the file there"
            )
        else:
            break
    return n


def gpst_to_utc(gpst_times):
    """A sequence of GPST datetimes as UTC datetimes (leap seconds from each date); warns once
    if a date lies after ``KNOWN_THROUGH``."""
    out = [t - timedelta(seconds=gpst_minus_utc_s(t)) for t in gpst_times]
    if out:
        warn_if_late(max(out))
    return out


def warn_if_late(utc):
    """Warn (once per call) if the UTC instant ``utc``, the last one turned from GPST, lies
    after ``KNOWN_THROUGH``."""
    if utc.date() > KNOWN_THROUGH:
        warnings.warn(
            f"GPST to UTC after {KNOWN_THROUGH}: arraycal's leap-second table is known good to "
            f"then and uses {LEAP_SECONDS[-1][1]} s; check IERS Bulletin C for a newer leap "
            "second (or set [time] gpst_to_utc = false and give offset_s.nav)",
            stacklevel=3,
        )
