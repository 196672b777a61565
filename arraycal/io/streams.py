"""The contract's stream files: nav.csv, sensors.csv and monitor.csv, read and checked."""

import warnings

import numpy as np

from ..data import Nav, Series
from ..errors import InputError
from .csvfile import Table, read_table
from .projected import enu_positions, true_headings_deg

NAV_COLUMNS = ("time_s", "x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg", "current_A")
SENSOR_COLUMNS = ("time_s", "sensor_id", "bx_nT", "by_nT", "bz_nT")
MONITOR_COLUMNS = ("time_s", "be_nT", "bn_nT", "bu_nT")
POSE_COLUMNS = ("x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg")
# a geomagnetic field reading lies well inside this band (nT); outside it a unit is wrong
_PLAUSIBLE_FIELD_NT = (1_000.0, 200_000.0)
# beyond these magnitudes a single value is not a measurement (a corrupt digit, 1e308): refused
# naming its line and column (time on any clock: 300 years of seconds)
MAX_TIME_S = 1e10
MAX_FIELD_NT = 1e6
NAV_LIMITS = {
    "time_s": (MAX_TIME_S, "s"),
    **{c: (1e7, "m") for c in ("x_m", "y_m", "z_m", "height_m")},
    **{c: (2e7, "m") for c in ("easting_m", "northing_m")},
    "lat_deg": (90.0, "deg"),
    "lon_deg": (360.0, "deg"),
    **{c: (1e6, "deg") for c in ("heading_deg", "grid_heading_deg")},
    **{c: (360.0, "deg") for c in ("pitch_deg", "roll_deg")},
    "current_A": (1e4, "A"),
}
# a monitor reading this far from the median of its four neighbours, and SPIKE_MADS times their
# usual spread, is a spike (a lost digit): left out, the monitor interpolated across it
SPIKE_NT = 100.0
SPIKE_MADS = 20.0


def within(values, table, column, *, limit):
    """``values``, or InputError at the first of them (a column of ``table``) beyond
    +-``limit[0]`` (in unit ``limit[1]``)."""
    limit, unit = limit
    if _inside(values, limit):
        return values
    bad = np.flatnonzero(~(np.abs(values) <= limit))
    if bad.size:
        k = bad[0]
        raise InputError(
            f"{float(values[k])!r} {unit} is out of range (at most {limit:g} {unit} in magnitude): "
            "a corrupt value",
            table.path,
            int(table.lines[k]),
            column,
        )
    return values


def _inside(values, limit):
    """Whether every one of ``values`` is within +-``limit`` (two reductions, no temporary
    array: NaN fails both)."""
    return values.size == 0 or bool(values.max() <= limit and values.min() >= -limit)


def _increasing(t, table, what):
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = bad[0] + 1
        kind = "duplicate" if t[k] == t[k - 1] else "backwards"
        raise InputError(
            f"{kind} time_s {float(t[k])!r} after {float(t[k - 1])!r}{what}",
            table.path,
            int(table.lines[k]),
            "time_s",
        )


def _plausible_field(magnitude, table):
    """InputError unless the median of the readings' ``magnitude`` (n,) nT is a geomagnetic
    field's."""
    mag = np.median(magnitude)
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
    t = read_table(path, logged=True)
    t.require(("time_s", *NAV_COLUMNS[5:]))
    for c, (limit, unit) in NAV_LIMITS.items():
        if t.has(c):
            within(t.number(c), t, c, limit=(limit, unit))
    time = t.number("time_s")
    if len(time) < 2:
        raise InputError(
            f"{len(time)} navigation epoch: at least two are needed to interpolate the coil's pose",
            path,
        )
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
    implausibly, the file's unit is wrong and it is refused. Each sensor's series are views of
    one array of the file's rows, gathered sensor by sensor (none where the file has its
    sensors one after another already)."""
    t = read_table(path, SENSOR_COLUMNS, text=("sensor_id",), logged=True)
    keys, codes = t.codes("sensor_id")
    t.release("sensor_id")
    time = t.number("time_s")
    t.release("time_s")
    b = _fields(t, ("bx_nT", "by_nT", "bz_nT"))
    within(time, t, "time_s", limit=(MAX_TIME_S, "s"))
    # the parsed table goes before the rows are gathered (400 sensors: 0.5 GB of 1.9 at the peak)
    lines = t.lines
    del t
    ends = np.cumsum(np.bincount(codes, minlength=len(keys)))
    starts = ends - np.diff(ends, prepend=0)
    first = starts  # each sensor's first row in the file
    if np.any(codes[1:] < codes[:-1]):  # each sensor's rows in file order: one stable sort
        order = np.argsort(codes, kind="stable")
        first = order[np.minimum(starts, len(order) - 1)]
        time, b, lines = time[order], b[order], lines[order]
        del order
    sensors, problems = {}, {}
    for c in np.argsort(first):  # the sensors in order of first appearance
        sid, rows = str(keys[c]), slice(int(starts[c]), int(ends[c]))
        sub = Table(path, {}, lines[rows])
        mine, field = time[rows], b[rows]
        _increasing(mine, sub, f" for sensor '{sid}'")
        try:
            _plausible_field(np.sqrt(np.einsum("ij,ij->i", field, field)), sub)
        except InputError as err:
            problems[sid] = str(err)
            continue
        if len(mine) > 2 and np.all(field == field[0]):
            problems[sid] = f"{path}: sensor '{sid}' output is constant: a dead channel"
            continue
        sensors[sid] = Series(mine, field)
    if not sensors:
        raise InputError(next(iter(problems.values())).split(": ", 1)[1], path)
    if dead is not None:
        dead.update(problems)
    return _shared_times(sensors)


def _shared_times(sensors):
    """``sensors`` with the sensors that sample at the same times holding one (read-only)
    array of them, not a view each of the file's column of times: where every sensor logs at
    the same epochs (one logger, one clock) that column is a quarter of the pass's data (400
    sensors: 190 MB a pass). Views are kept where no two sensors share their times."""
    groups = {}  # (size, first, last) -> [times, sensor ids]
    for sid, s in sensors.items():
        t = s.time_s
        for same in groups.setdefault((t.size, t[0], t[-1]), []):
            if np.array_equal(same[0], t):
                same[1].append(sid)
                break
        else:
            groups[(t.size, t[0], t[-1])].append([t, [sid]])
    every = [g for gs in groups.values() for g in gs]
    if len(every) == len(sensors):
        return sensors
    for t, ids in every:
        t = t.copy()
        t.flags.writeable = False
        for sid in ids:
            sensors[sid] = Series(t, sensors[sid].b_nT)
    return sensors


def _fields(t, columns):
    b, inside = np.empty((len(t), len(columns))), True
    for i, c in enumerate(columns):  # a column at a time: not three columns and their stack
        t.number_into(b[:, i], c)
        t.release(c)  # (the checks below read b and the line numbers)
        inside &= _inside(b[:, i], MAX_FIELD_NT)
    for i, c in enumerate(columns if not inside else ()):  # the first bad value's error
        within(b[:, i], t, c, limit=(MAX_FIELD_NT, "nT"))
    return b


def read_monitor(path):
    """monitor.csv: ENU field readings (nT); isolated spikes left out with a warning
    (``spikes``)."""
    t = read_table(path, MONITOR_COLUMNS, logged=True)
    time = within(t.number("time_s"), t, "time_s", limit=(MAX_TIME_S, "s"))
    _increasing(time, t, "")
    b = _fields(t, MONITOR_COLUMNS[1:])
    _plausible_field(np.linalg.norm(b, axis=1), t)
    bad, dev = spikes(b)
    if bad.any():
        k = np.flatnonzero(bad)
        dev = dev[k].max()
        warnings.warn(
            f"{path}, line{'s' if k.size > 1 else ''} "
            f"{', '.join(str(int(t.lines[j])) for j in k[:5])}{' ...' if k.size > 5 else ''}: "
            f"{k.size} monitor reading{'s' if k.size > 1 else ''} off by up to {dev:.4g} nT "
            "from their neighbours (spikes, a lost digit?): left out",
            stacklevel=3,
        )
        time, b = time[~bad], b[~bad]
    return Series(time, b)


def spikes(b):
    """(n,) true for readings ``b`` (n, 3) nT, in time order, more than SPIKE_NT and SPIKE_MADS
    robust deviations (the median absolute deviation of every reading from its neighbours)
    from the median of their four nearest neighbours on some axis (a Hampel filter): the
    geomagnetic field does not jump from one sample to the next and back. Also returns each
    reading's largest deviation (n,) nT."""
    n = len(b)
    if n < 5:
        return np.zeros(n, bool), np.zeros(n)
    pad = np.concatenate([b[:2][::-1], b, b[-2:][::-1]])
    near = np.stack([pad[j : j + n] for j in (0, 1, 3, 4)])
    dev = np.abs(b - np.median(near, axis=0))
    mad = 1.4826 * np.median(dev, axis=0)
    return np.any((dev > SPIKE_NT) & (dev > SPIKE_MADS * mad), axis=1), dev.max(axis=1)
