"""The contract's stream files: nav.csv, sensors.csv and monitor.csv, read and checked."""

import numpy as np

from ..data import Nav, Series
from ..errors import InputError
from .csvfile import Table, read_table, release_unused
from .projected import enu_positions, true_headings_deg

NAV_COLUMNS = ("time_s", "x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg", "current_A")
SENSOR_COLUMNS = ("time_s", "sensor_id", "bx_nT", "by_nT", "bz_nT")
MONITOR_COLUMNS = ("time_s", "be_nT", "bn_nT", "bu_nT")
POSE_COLUMNS = ("x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg")
# a geomagnetic field reading lies well inside this band (nT); outside it a unit is wrong
_PLAUSIBLE_FIELD_NT = (1_000.0, 200_000.0)


def _increasing(t, table, what):
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = bad[0] + 1
        kind = "duplicate" if t[k] == t[k - 1] else "backwards"
        raise InputError(
            f"{kind} time_s {t[k]!r} after {t[k - 1]!r}{what}",
            table.path,
            int(table.lines[k]),
            "time_s",
        )


def _plausible_field(b, table):
    mag = np.median(np.linalg.norm(b, axis=1))
    lo, hi = _PLAUSIBLE_FIELD_NT
    if not lo <= mag <= hi:
        raise InputError(
            f"median field magnitude {mag:.4g} nT is implausible for a geomagnetic "
            f"reading (expected {lo:.0f} to {hi:.0f} nT): wrong unit "
            "(microtesla or tesla given as nanotesla)?",
            table.path,
        )


def read_nav(path, site=None):
    """nav.csv: site ENU ``x_m, y_m, z_m``, or with a ``site`` (geodesy.Site) WGS84
    ``lat_deg, lon_deg, height_m`` or, with its ``crs``, ``easting_m, northing_m, height_m``
    instead; ``heading_deg`` (true) or ``grid_heading_deg`` (see ``arraycal.io.projected``)."""
    t = read_table(path)
    t.require(("time_s", *NAV_COLUMNS[5:]))
    time = t.number("time_s")
    _increasing(time, t, "")
    xyz = enu_positions(t, site, "height_m")
    heading = true_headings_deg(t, site, xyz)
    pose = np.column_stack([xyz, heading, t.numbers(POSE_COLUMNS[4:])])
    # a boat at sea rolls and pitches by degrees: attitudes that never leave +-0.5 with headings
    # inside +-2 pi are radians written where degrees are due
    if (
        len(time) > 20
        and np.abs(pose[:, 3]).max() <= 2 * np.pi + 1e-6
        and np.abs(pose[:, 4:]).max() < 0.5
        and np.ptp(pose[:, 3]) > 0.05
    ):
        raise InputError(
            "heading, pitch and roll look like radians (headings within +-2 pi, "
            "pitch and roll within +-0.5): the contract wants degrees",
            path,
            column="heading_deg",
        )
    pose[:, 3:] = np.radians(pose[:, 3:])
    current = t.number("current_A")
    if not np.any(current != 0):
        raise InputError(
            "current_A is 0 throughout: the coil was never on", path, column="current_A"
        )
    return Nav(time, pose, current)


def read_sensors(path, dead=None):
    """Sensor series by id. A sensor whose output is constant or not a geomagnetic reading
    (a dead channel) is left out and named in ``dead`` (id -> reason); if every sensor reads
    implausibly, the file's unit is wrong and it is refused."""
    t = read_table(path, SENSOR_COLUMNS, text=("sensor_id",))
    keys, codes = t.codes("sensor_id")
    time, b = t.number("time_s"), t.numbers(("bx_nT", "by_nT", "bz_nT"))
    # each sensor's rows in file order, the sensors in order of first appearance: one sort
    order = np.argsort(codes, kind="stable")
    ends = np.cumsum(np.bincount(codes, minlength=len(keys)))
    starts = ends - np.diff(ends, prepend=0)
    sensors, problems = {}, {}
    for c in np.argsort(order[starts]):
        sid, rows = str(keys[c]), order[starts[c] : ends[c]]
        sub = Table(t.path, {}, t.lines[rows])
        _increasing(time[rows], sub, f" for sensor '{sid}'")
        try:
            _plausible_field(b[rows], sub)
        except InputError as err:
            problems[sid] = str(err)
            continue
        if len(rows) > 2 and np.all(np.ptp(b[rows], axis=0) == 0):
            problems[sid] = f"{path}: sensor '{sid}' output is constant: a dead channel"
            continue
        sensors[sid] = Series(time[rows], b[rows])
    del t
    release_unused()
    if not sensors:
        raise InputError(next(iter(problems.values())).split(": ", 1)[1], path)
    if dead is not None:
        dead.update(problems)
    return sensors


def read_monitor(path):
    t = read_table(path, MONITOR_COLUMNS)
    time = t.number("time_s")
    _increasing(time, t, "")
    b = t.numbers(("be_nT", "bn_nT", "bu_nT"))
    _plausible_field(b, t)
    return Series(time, b)
