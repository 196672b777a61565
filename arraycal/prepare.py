"""From pass data to the observations the estimator fits (paper section 3.5).

For each (sensor, pass): correct the sensor lag, interpolate navigation to the sensor sample times
(heading and roll unwrapped), classify samples as coil on / off from ``current_A`` (leaving out
samples whose averaging window meets a switching edge), subtract the mean coil-off reading, and
form the monitor fluctuation relative to the same coil-off times.
"""

import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from .errors import InputError
from .model import CoilGeometry
from .noise import NoiseSpec
from .views import memory_key

MIN_BACKGROUND_SAMPLES = 5
CLOCK_RATE_HALF_WINDOW_S = 1.0  # own clocks' navigation rates: over +-1 s (``prepare``)


@dataclass
class Observations:
    """Coil-on samples of one sensor in one pass, ready to fit.

    ``time_s`` (n,) lag-corrected; ``coil_pose`` (n, 6) m/rad interpolated navigation and
    ``coil_rate`` (n, 6) its time derivative (m/s, rad/s), for a clock-offset correction;
    ``ampere_turns`` (n,); ``b_nT`` (n, 3) reading minus mean coil-off reading (sensor axes);
    ``dmon_nT`` (n, 3) monitor fluctuation relative to the coil-off mean (ENU; zeros without a
    monitor); ``background_nT`` (3,) the mean coil-off reading; ``noise`` the pass's
    ``NoiseSpec``; ``dmon_rate`` (n, 3) nT/s the monitor fluctuation's rate over the monitor's
    interval, for a sensor on its own clock with a monitor (else None).
    """

    sensor_id: str
    pass_name: str
    coil: CoilGeometry
    time_s: np.ndarray
    coil_pose: np.ndarray
    coil_rate: np.ndarray
    ampere_turns: np.ndarray
    b_nT: np.ndarray
    dmon_nT: np.ndarray
    background_nT: np.ndarray
    n_off: int
    has_monitor: bool
    noise: NoiseSpec = field(default_factory=NoiseSpec)
    fluct_nT: np.ndarray | None = None  # the fluctuation subtracted from b_nT (n, 3), sensor axes
    background_extra_nT: float = 0.0  # a line's own background error, 1-sigma (by_line)
    background_trend_nT: float = 0.0  # and its trend over the line, 1-sigma at its ends
    dmon_rate: np.ndarray | None = None

    def __len__(self):
        return self.time_s.size

    def subset(self, keep, into=None):
        """The same observations restricted to the samples where ``keep`` (n,) is true;
        ``into`` maps some of its fields to arrays (kept rows, ...) that their kept rows are
        written into (the subset's fields are then those arrays)."""
        keys = ("time_s", "coil_pose", "coil_rate", "ampere_turns", "b_nT", "dmon_nT")
        keys += ("dmon_rate",) * (self.dmon_rate is not None)
        keys += ("fluct_nT",) * (self.fluct_nT is not None)
        if np.asarray(keep).dtype != bool:  # (np.compress would take an index array as a mask)
            raise TypeError("subset takes a boolean mask")
        into = into or {}
        return replace(
            self, **{k: np.compress(keep, getattr(self, k), 0, into.get(k)) for k in keys}
        )


def prepare(passes, sensor_ids=None, time_offsets=None, *, fluctuations=None, sensor_clocks=None):
    """Observations for every sensor of every pass (or only ``sensor_ids``), as a list.

    ``time_offsets`` maps a pass name to a clock offset tau (s) of its seabed sensors: their
    lag-corrected times plus tau are the navigation (and monitor) clock's times.
    ``fluctuations`` maps a pass name to its ``fluctuation.PassFluctuation`` (estimated at the
    same offsets): each sensor's background and fluctuation are then that stage's, functions
    of time, instead of its mean coil-off reading and the monitor's record.
    ``sensor_clocks`` maps (pass name, sensor id) to the (offset s, drift, reference time s) of
    a sensor on its own clock, which replaces tau for it: lag-corrected time t plus offset plus
    drift (t - reference). Such a sensor's navigation rate is the mean over
    +-``CLOCK_RATE_HALF_WINDOW_S``, not over one navigation interval: its clock is estimated from
    its data alone, and the noise of rates from one interval would pass for information on it.

    A sensor with no coil-on sample in a pass contributes nothing for that pass. Raises InputError
    when a pass has coil-on samples for a sensor but too few coil-off samples for its background,
    or when streams do not overlap in time. Sensors of a pass sampled at the same times share
    what depends on the times alone (the navigation and monitor there: computed once, the
    arrays shared).
    """
    out = []
    for p in passes:
        shared = {}
        for sid, series in p.sensors.items():
            if sensor_ids is not None and sid not in sensor_ids:
                continue
            tau = (time_offsets or {}).get(p.name, 0.0)
            fl = (fluctuations or {}).get(p.name)
            clock = (sensor_clocks or {}).get((p.name, sid))
            obs = _prepare_one(p, sid, series, tau=tau, clock=clock, shared=shared, fl=fl)
            if obs is not None:
                out.append(obs)
    return out


def interpolate_nav(nav, times):
    """Navigation pose (n, 6) linearly interpolated at ``times``; angles unwrapped first."""
    pose = nav.pose.copy()
    pose[:, 3:] = np.unwrap(pose[:, 3:], axis=0)
    return np.column_stack([np.interp(times, nav.time_s, pose[:, i]) for i in range(6)])


def classify_coil(nav, times, interval):
    """Per sample: +1 coil on, 0 coil off, -1 left out (a switch within its averaging window).

    ``interval`` is the sensor's sample interval: each sample is taken to represent the window
    [t - interval/2, t + interval/2]; the navigation epochs that bracket the window decide.
    """
    eps = 1e-6 * interval
    lo = np.searchsorted(nav.time_s, times - interval / 2 + eps, "right") - 1
    hi = np.searchsorted(nav.time_s, times + interval / 2 - eps, "left")
    lo = np.clip(lo, 0, nav.time_s.size - 1)
    hi = np.clip(hi, 0, nav.time_s.size - 1)
    cur = nav.current_A
    is_on = (cur != 0).astype(int)
    c_on = np.concatenate([[0], np.cumsum(is_on)])
    n_on = c_on[hi + 1] - c_on[lo]
    width = hi - lo + 1
    # a coil-on window must also keep one current (polarity or level changes are switches)
    same = np.abs(cur[hi] - cur[lo]) <= 1e-3 * np.maximum(np.abs(cur[lo]), 1e-12)
    state = np.full(times.size, -1)
    state[n_on == 0] = 0
    state[(n_on == width) & same] = 1
    outside = (times < nav.time_s[0]) | (times > nav.time_s[-1])
    state[outside] = -1
    return state


def spike_free(b, off, k=6.0):
    """The coil-off samples ``off`` (mask) whose reading ``b`` lies within k robust deviations
    (MAD) of the coil-off median on every axis (mask): one 100 nT spike would otherwise shift
    the background of every coil-on sample. The monitor's background is taken over the same
    samples."""
    at = np.flatnonzero(off)
    dev = np.abs(b[at] - np.median(b[at], axis=0))
    mad = 1.4826 * np.median(dev, axis=0) + 0.05
    out = np.zeros(np.shape(off), bool)
    out[at] = np.all(dev <= k * mad, axis=1)
    return out


def in_gap(times, stream, factor=5.0):
    """True (n,) where ``times`` fall outside ``stream``'s record or inside one of its gaps
    longer than ``factor`` times its median interval; and the gaps as (start, end) pairs."""
    dt = np.diff(stream)
    big = np.flatnonzero(dt > factor * np.median(dt)) if dt.size else np.array([], int)
    gaps = [(stream[k], stream[k + 1]) for k in big]
    out = (times < stream[0]) | (times > stream[-1])
    for a, b in gaps:
        out |= (times > a) & (times < b)
    return out, gaps


@dataclass
class _Timebase:
    """What a pass gives at one set of sample times, whichever sensor took them: the coil
    state, the navigation and monitor gaps they meet, and at the coil-on samples (``on``,
    before any is dropped for the monitor: ``cover``) the navigation, its rate and current."""

    t: np.ndarray
    on: np.ndarray
    off: np.ndarray
    lost: int
    gaps: list
    cover: np.ndarray = None
    monitor_gaps: list = None
    mon: np.ndarray = None
    pose: np.ndarray = None
    rate: np.ndarray = None
    current: np.ndarray = None
    rate_half_s: float = 0.0  # the rates' half window (s)
    kept: dict = field(default_factory=dict)  # arrays its sensors share (``shared``)

    def shared(self, key, make):
        """``make()``, made once for every sensor on this time base (the same values: one
        array, not one per sensor: 400 sensors' observations took 1.3 GB, each its own copy
        of the times, ampere-turns and geographic fluctuation)."""
        if key not in self.kept:
            self.kept[key] = make()
        return self.kept[key]


def _timebase(p, t, shared, own_clock=False):
    key = (t.size, hash(t.tobytes()), own_clock)
    tb = shared.get(key)
    if tb is not None and np.array_equal(tb.t, t):
        return tb
    interval = float(np.median(np.diff(t))) if t.size > 1 else 1.0
    state = classify_coil(p.nav, t, interval)
    nav_gap, gaps = in_gap(t, p.nav.time_s)
    lost = int(((state == 1) & nav_gap & (t > p.nav.time_s[0]) & (t < p.nav.time_s[-1])).sum())
    state[nav_gap] = -1
    tb = shared[key] = _Timebase(t, state == 1, state == 0, lost, gaps)
    if not tb.on.any() or tb.off.sum() < MIN_BACKGROUND_SAMPLES:
        return tb
    on = tb.on
    if p.monitor is not None:
        mt = p.monitor.time_s
        outside, tb.monitor_gaps = in_gap(t, mt)
        tb.cover = ~outside
        if not tb.cover[on].any():
            return tb
        on = on & tb.cover
        tb.mon = np.column_stack([np.interp(t, mt, p.monitor.b_nT[:, i]) for i in range(3)])
    tb.pose = interpolate_nav(p.nav, t[on])
    h = 0.5 * float(np.median(np.diff(p.nav.time_s)))
    if own_clock:
        h = max(h, CLOCK_RATE_HALF_WINDOW_S)
    tb.rate = (interpolate_nav(p.nav, t[on] + h) - interpolate_nav(p.nav, t[on] - h)) / (2 * h)
    tb.rate_half_s = h
    tb.current = np.interp(t[on], p.nav.time_s, p.nav.current_A)
    return tb


def _prepare_one(p, sid, series, *, tau=0.0, clock=None, shared=None, fl=None):
    t = series.time_s - p.sensor_lag_s
    t = t + tau if clock is None else t + clock[0] + clock[1] * (t - clock[2])
    where = p.path / "sensors.csv" if p.path else f"pass {p.name}"
    if t[-1] < p.nav.time_s[0] or t[0] > p.nav.time_s[-1]:
        nav_file = (p.meta.get("nav") or {}).get("file", "nav.csv")
        raise InputError(
            f"sensor '{sid}' samples {t[0]:.3f}-{t[-1]:.3f} s and the navigation ({nav_file}) "
            f"{p.nav.time_s[0]:.3f}-{p.nav.time_s[-1]:.3f} s do not overlap in time "
            "(clocks or lag wrong?)",
            where,
        )
    tb = _timebase(p, t, {} if shared is None else shared, clock is not None)
    if tb.lost:
        warnings.warn(
            f"pass {p.name}, sensor {sid}: {tb.lost} coil-on samples fall in navigation "
            f"gaps ({', '.join(f'{a:.1f}-{b:.1f} s' for a, b in tb.gaps)}) and were left "
            "out",
            stacklevel=3,
        )
    on, off = tb.on, tb.off
    if not on.any():
        return None
    if off.sum() < MIN_BACKGROUND_SAMPLES:
        raise InputError(
            f"sensor '{sid}' has {int(off.sum())} coil-off samples in this pass; "
            f"its background needs at least {MIN_BACKGROUND_SAMPLES}",
            where,
        )
    off = spike_free(series.b_nT, off)
    if p.monitor is not None:
        mt, cover = p.monitor.time_s, tb.cover
        if not cover[on].any():
            raise InputError(
                f"monitor covers {mt[0]:.3f}-{mt[-1]:.3f} s, sensor '{sid}' coil-on "
                f"samples {t[on][0]:.3f}-{t[on][-1]:.3f} s: they do not overlap",
                p.monitor.path or (p.path / "monitor.csv" if p.path else None),
            )
        dropped = int((on & ~cover).sum())
        if dropped:
            gaps = tb.monitor_gaps
            said = f" (gaps {', '.join(f'{a:.1f}-{b:.1f} s' for a, b in gaps)})" if gaps else ""
            warnings.warn(
                f"pass {p.name}, sensor {sid}: {dropped} coil-on samples outside the "
                f"monitor record{said} were left out",
                stacklevel=3,
            )
        on = on & cover
        off = off & cover
    nav_rate, rate = tb.rate, None
    if clock is not None:  # rates as their noise leaves them (``calibrated_rates``)
        nav_noise = 2 * p.noise.nav_variance() / (2 * tb.rate_half_s) ** 2
        nav_rate = calibrated_rates(t[on], tb.rate, nav_noise)
        if p.monitor is not None and p.monitor.time_s.size > 1:
            lag, gain = _transfer_of(fl)
            rate, half = _monitor_rate(p.monitor, t[on] - lag)
            rate = calibrated_rates(t[on], rate, np.full(3, 2 * p.noise.monitor_nT**2) / half**2)
            rate = rate / gain  # the fluctuation's rate as the array sees it
    if fl is not None and sid in fl.background:
        return _corrected(p, sid, series, tb, fl=fl, on=on, off=off, rates=(nav_rate, rate))
    background = series.b_nT[off].mean(axis=0)
    if p.monitor is not None:
        dmon = tb.mon[on] - tb.mon[off].mean(axis=0)
    else:
        dmon = np.zeros((int(on.sum()), 3))
    return Observations(
        sid,
        p.name,
        p.coil,
        tb.shared("t", lambda: t[on]),
        tb.pose,
        nav_rate,
        tb.shared("at", lambda: p.coil.turns * tb.current),
        series.b_nT[on] - background,
        dmon,
        background,
        int(off.sum()),
        p.monitor is not None,
        p.noise,
        rate,
    )


def _corrected(p, sid, series, tb, *, fl, on, off, rates):
    """The observations with the background and fluctuation of ``fl`` taken off the readings:
    no monitor term is left to the model; the fluctuation's error counts as a monitor's."""
    background = fl.background.at(sid, on)  # made there alone (``passgrid.Backgrounds``)
    b = series.b_nT[on] - background
    local = fl.fluctuation.get(sid)
    if local is not None:
        b = b - local[on]
    noise = p.noise
    if fl.source != "none":
        noise = replace(noise, monitor_nT=fl.noise_nT)
    drift = fl.drift.get(sid)
    extra = trend = 0.0
    if drift is not None and drift.bridge_nT > 0:  # a walking background: each line's own
        # error, a constant: the bridge's mean over the line (variance q gap / 12, a third of
        # its mid-line q gap / 4: with that, realism24's "all together" had NEES 5.3, under its
        # band) and a window's noise; the trend within the line is considered (``trend``)
        extra = float(np.hypot(drift.bridge_nT / np.sqrt(3), drift.knot_nT))
        trend = float(drift.bridge_nT)
    n = int(on.sum())
    enu = fl.enu.get(sid)
    if enu is None:
        enu = np.zeros((n, 3))
    else:  # the monitor's record is every sensor's on one time base: one array
        enu = tb.shared(("enu", memory_key(enu)), lambda: enu[on])
    return Observations(
        sid,
        p.name,
        p.coil,
        tb.shared("t", lambda: tb.t[on]),
        tb.pose,
        rates[0],
        tb.shared("at", lambda: p.coil.turns * tb.current),
        b,
        enu,
        np.einsum("ij->j", background) / max(n, 1),  # (a mean: 0.08 ms, numpy's 0.34, 26k rows)
        int(off.sum()),
        fl.source != "none",
        noise,
        dmon_rate=rates[1],
        fluct_nT=None if local is None else local[on],
        background_extra_nT=float(extra),
        background_trend_nT=trend,
    )


def by_line(observations):
    """Each observation cut into its lines (runs of samples between coil-off windows: gaps of
    more than five sample intervals), so that each line gets its own background error: where
    the background is a function of time, what the windows cannot say of it between them
    (``background_extra_nT``) is one error per line, estimated with the poses."""
    out = []
    for o in observations:
        if not o.background_extra_nT > 0 or len(o) < 2:
            out.append(o)
            continue
        dt = np.diff(o.time_s)
        cuts = np.flatnonzero(dt > 5 * np.median(dt)) + 1
        if not cuts.size:
            out.append(o)
            continue
        line = np.zeros(len(o), int)
        line[cuts] = 1
        line = np.cumsum(line)
        out += [o.subset(line == k) for k in range(line[-1] + 1)]
    return out


def _transfer_of(fl):
    """The monitor's lag (s) and gain (3,) as the fluctuation stage ``fl`` found them (0 and 1
    without)."""
    t = None if fl is None else fl.transfer
    if t is None:
        return 0.0, np.ones(3)
    gain = np.where(np.isfinite(t.gain), t.gain, t.prior.gain)
    return float(t.lag_s), gain


def _monitor_rate(monitor, times):
    """The monitor's rate of change (n, 3) nT/s at ``times`` over one monitor interval, and
    that interval (s)."""
    h = 0.5 * float(np.median(np.diff(monitor.time_s)))
    b, mt = monitor.b_nT, monitor.time_s
    ahead = np.column_stack([np.interp(times + h, mt, b[:, i]) for i in range(3)])
    behind = np.column_stack([np.interp(times - h, mt, b[:, i]) for i in range(3)])
    return (ahead - behind) / (2 * h), 2 * h


def calibrated_rates(times, rate, noise_var, gap_s=5.0):
    """Rates (n, k) as their noise leaves them: on each line (samples ``times`` closer than
    ``gap_s``), each column's mean plus its departures from it shrunk by
    max(0, 1 - noise / their variance), ``noise_var`` (k,) the variance a rate's noise alone
    would give. The first-order clock term (rate x offset) is a regression on the rates:
    their noise, taken for motion, would pass for information on the clock (errors in
    variables), and this expectation of the true rate given the noisy one keeps it out."""
    out = np.array(rate, float)
    cut = np.flatnonzero(np.diff(times) > gap_s) + 1
    for rows in np.split(np.arange(len(times)), cut):
        if rows.size < 2:
            continue
        part = out[rows]
        mean = part.mean(axis=0)
        var = part.var(axis=0)
        keep = np.clip(1.0 - np.asarray(noise_var) / np.where(var > 0, var, np.inf), 0.0, 1.0)
        out[rows] = mean + keep * (part - mean)
    return out
