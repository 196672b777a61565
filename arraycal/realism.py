"""The real sea in the simulator: what a survey meets beyond the paper's error model.

Three scenario tables (keys, units and defaults documented in ``scenarios/paper.toml``), each a
twin experiment for the estimator; at their defaults the simulation is exactly what it was
without them:

- ``[sensor_drift]``: during a pass each seabed sensor's offset drifts (a linear rate plus a
  random walk, in the sensor's own axes) and its pitch and roll creep (soft sediment settling),
  which turns the ~50,000 nT main field into a slowly changing reading;
- ``[monitor]`` ``gain``, ``lag_s``, ``interval_s``, ``stamp``: the monitor is a distant station
  that sees the fluctuation through a transfer (a gain and a lag), and may record interval means
  (IAGA-2002 second or minute values) stamped at the start, centre or end of their interval;
- ``[sensor_clocks]``: sensors that log on their own clock, each with an offset and a drift.

Their draws come from random streams of their own, derived from the simulation's seeds
(``stream``): turning one on changes no other draw, so each case has the clean case's noise.
Units: seconds, nanotesla, radians inside; the scenario's keys carry theirs in their names.
"""

from dataclasses import dataclass, field

import numpy as np

IDENTITY = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
STAMPS = {"start": 0.0, "centre": -0.5, "end": -1.0}  # window start, in intervals from the stamp

# stream tags: one random stream per departure (``stream``)
OFFSET_DRIFT, TILT_CREEP, MONITOR, CLOCKS = 1301, 1302, 1303, 1401


@dataclass(frozen=True)
class SensorDrift:
    """``[sensor_drift]``: 1-sigma figures, drawn per sensor and per pass.

    ``offset_rate_nT_per_h`` the linear offset drift rate, per axis; ``random_walk_nT_per_sqrt_h``
    the random walk's intensity (after h hours its 1-sigma is this times sqrt(h)), per axis;
    ``tilt_creep_deg_per_h`` the rate of pitch and of roll (each)."""

    offset_rate_nT_per_h: float = 0.0
    random_walk_nT_per_sqrt_h: float = 0.0
    tilt_creep_deg_per_h: float = 0.0

    @property
    def offset(self):
        return self.offset_rate_nT_per_h > 0 or self.random_walk_nT_per_sqrt_h > 0

    @property
    def creep(self):
        return self.tilt_creep_deg_per_h > 0


@dataclass(frozen=True)
class MonitorTransfer:
    """How the monitor sees the array's fluctuation dB(t) (ENU, nT)::

        monitor(t) = B_stable + gain @ dB(t + lag_s) + noise

    ``gain`` 3 x 3 rows (ENU); ``lag_s`` > 0: the monitor sees the fluctuation earlier. With
    ``interval_s`` > 0 the monitor writes one value per interval, the mean over it, at stamps
    that are whole multiples of ``interval_s`` and fall at the interval's ``stamp`` (``start``,
    ``centre`` or ``end``); with 0, instantaneous samples at the monitor's rate."""

    gain: tuple = IDENTITY
    lag_s: float = 0.0
    interval_s: float = 0.0
    stamp: str = "centre"

    @property
    def identity(self):
        return np.array_equal(self.gain, IDENTITY) and self.lag_s == 0 and self.interval_s == 0


@dataclass(frozen=True)
class SensorClocks:
    """``[sensor_clocks]``: the sensors ``own`` (ids) that log on their own clock. Such a
    sensor's stamp t_s of a sample taken at navigation-clock time T satisfies

        T = t_s + offset + drift * 1e-6 * (t_s - reference_time_s)

    (the solver's convention: offset > 0, the clock is late by that much; drift > 0, it falls
    further behind, in ppm); offset (s) and drift (ppm) drawn with 1-sigma ``offset_s`` and
    ``drift_ppm`` (``distribution``: gaussian, uniform within +-, or sign: +-), or ``given`` per
    sensor (id -> (s, ppm)). ``reference_time_s`` None: the first pass's start."""

    own: tuple = ()
    offset_s: float = 0.0
    drift_ppm: float = 0.0
    distribution: str = "gaussian"
    reference_time_s: float | None = None
    given: dict = field(default_factory=dict)


def stream(seed, noise_seed, tag):
    """The random stream ``tag`` of a simulation (seed, noise_seed): independent of the main one."""
    return np.random.default_rng([seed, tag] if noise_seed is None else [seed, noise_seed, tag])


def unit_draw(rng, kind, n):
    """n draws of unit scale: 'gaussian' N(0, 1), 'uniform' in [-1, 1], 'sign' +-1."""
    if kind == "gaussian":
        return rng.standard_normal(n)
    if kind == "uniform":
        return rng.uniform(-1.0, 1.0, n)
    return rng.choice([-1.0, 1.0], n)


def draw_offset_drift(spec, rng, t_s, n_sensors):
    """Per sensor (rate (3,) nT/h, walk (N, 3) nT, offset (N, 3) nT) at times ``t_s`` (N,) s of
    one pass: offset = ``rate (t - t_0) + w(t)``, w the random walk from 0 at t_0 = t_s[0].
    Draws per sensor in turn: the rate (3), then the walk's N - 1 steps (3 each)."""
    t = np.asarray(t_s, float)
    dt_h = np.diff(t) / 3600.0
    out = []
    for _ in range(n_sensors):
        rate = spec.offset_rate_nT_per_h * rng.standard_normal(3)
        steps = rng.standard_normal((t.size - 1, 3)) * np.sqrt(dt_h)[:, None]
        walk = np.vstack([np.zeros(3), np.cumsum(spec.random_walk_nT_per_sqrt_h * steps, axis=0)])
        out.append((rate, walk, rate * ((t - t[0]) / 3600.0)[:, None] + walk))
    return out


def draw_tilt_creep(spec, rng, n_sensors):
    """Each sensor's (pitch, roll) creep rates (n_sensors, 2) in rad/s."""
    return np.radians(spec.tilt_creep_deg_per_h) / 3600.0 * rng.standard_normal((n_sensors, 2))


def crept_pose(pose, rates_rad_s, t_s, t_mid_s):
    """A pose (6,) m/rad as six components over times ``t_s``: pitch and roll changed by
    ``rates_rad_s`` (2,) times (t - t_mid_s); at ``t_mid_s`` the pose itself."""
    dt = np.asarray(t_s, float) - t_mid_s
    p = list(pose)
    return p[:4] + [p[4] + rates_rad_s[0] * dt, p[5] + rates_rad_s[1] * dt]


def draw_clocks(spec, rng, ids):
    """{id: (offset s, drift ppm)} of the sensors on their own clock, in ``ids`` order: two draws
    per such sensor (offset, drift), replaced by its ``given`` values where it has them."""
    out = {}
    for sid in ids:
        if sid in spec.own:
            u = unit_draw(rng, spec.distribution, 2)
            out[sid] = (spec.offset_s * u[0], spec.drift_ppm * u[1])
            if sid in spec.given:
                out[sid] = tuple(float(v) for v in spec.given[sid])
    return out


def clock_stamps(t_s, offset_s, drift_ppm, reference_time_s):
    """The stamps (s) an own clock (``SensorClocks``) puts on samples taken at navigation-clock
    times ``t_s``: the exact inverse of T = t + offset + drift 1e-6 (t - reference)."""
    d = drift_ppm * 1e-6
    return (np.asarray(t_s, float) - offset_s + d * reference_time_s) / (1.0 + d)


def monitor_times(transfer, t_samples, *, t_start_s, t_end_s, dt_s):
    """The monitor's stamps (n,) and the array-clock times (n, m) of the fluctuation each value
    holds (m = 1: a sample; else the points of its interval mean), for a pass over
    [t_start_s, t_end_s] whose fluctuation changes every ``dt_s``; ``t_samples`` the stamps of
    instantaneous samples. Interval stamps cover the pass and an interval past either end."""
    if transfer.interval_s == 0:
        stamps = np.asarray(t_samples, float)
        return stamps, stamps[:, None] + transfer.lag_s
    w = transfer.interval_s
    stamps = np.arange(np.floor(t_start_s / w) - 1, np.ceil(t_end_s / w) + 2) * w
    m = max(8, 4 * int(np.ceil(w / dt_s)))
    within = (STAMPS[transfer.stamp] + (np.arange(m) + 0.5) / m) * w
    return stamps, stamps[:, None] + within[None, :] + transfer.lag_s


def monitor_values(transfer, fluctuation_nT):
    """The monitor's fluctuation (n, 3) nT from the array's at its times (n, m, 3): the mean
    over each value's points, through the gain."""
    return np.asarray(fluctuation_nT, float).mean(axis=1) @ np.asarray(transfer.gain, float).T


def drift_doc(spec, by_pass):
    """truth.json's ``offset_drift``: ``by_pass`` {pass: {id: (rate, walk, offset)}} as drawn by
    ``draw_offset_drift``."""
    return {
        "model": "reading += rate * (t - t0) + w(t) in the sensor's axes, t0 the pass's first "
        "sample, w a random walk from 0 at t0; largest_departure_nT: the largest |offset - its "
        "mean over the pass| per axis",
        "offset_rate_nT_per_h": spec.offset_rate_nT_per_h,
        "random_walk_nT_per_sqrt_h": spec.random_walk_nT_per_sqrt_h,
        "passes": {
            name: {
                sid: {
                    "rate_nT_per_h": rate,
                    "random_walk_end_nT": walk[-1],
                    "offset_end_nT": off[-1],
                    "largest_departure_nT": np.abs(off - off.mean(axis=0)).max(axis=0),
                }
                for sid, (rate, walk, off) in sensors.items()
            }
            for name, sensors in by_pass.items()
        },
    }


def creep_doc(spec, by_pass):
    """truth.json's ``tilt_creep``: ``by_pass`` {pass: {id: dict}} of each sensor's rates (deg/h),
    the pass's mid-time and its pose at the pass's start and end (m, deg)."""
    return {
        "model": "pitch and roll change at a constant rate through each pass; the pose of "
        "truth.csv, sensors.pose_m_deg and moved_pose_m_deg is the one at the pass's mid-time "
        "(mid_time_s), its mean over the pass; main_field_change_nT: the stable field's reading "
        "(sensor axes) at the pass's end minus at its start",
        "tilt_creep_deg_per_h": spec.tilt_creep_deg_per_h,
        "passes": by_pass,
    }


def monitor_doc(present, transfer):
    """truth.json's ``monitor``: whether there is one, and its transfer."""
    return {
        "present": bool(present),
        "model": "monitor(t) = B_stable + gain @ dB(t + lag_s) + noise, dB the array's "
        "fluctuation (ENU); with interval_s > 0 each value the mean over its interval, stamped "
        "at its start, centre or end (stamp), stamps whole multiples of interval_s",
        "gain": np.asarray(transfer.gain, float),
        "lag_s": transfer.lag_s,
        "interval_s": transfer.interval_s,
        "stamp": transfer.stamp,
    }


def clocks_doc(spec, clocks, reference_time_s, pass_spans):
    """truth.json's ``clocks``: each own clock's offset and drift, and how late it is (s) at the
    start and end of every pass (``pass_spans`` {pass: (t_start, t_end)} navigation-clock s)."""
    return {
        "model": "navigation time T = t + offset_s + drift_ppm * 1e-6 * (t - reference_time_s) "
        "for the clock's stamp t (the solver's convention: offset_s > 0 the clock is late); its "
        "offset at another reference r: offset_s + drift_ppm * 1e-6 * (r - reference_time_s); "
        "late_at_pass_s: T - t at each pass's first and last instant; the other sensors share "
        "the navigation clock (stamps T + sampling.clock_offset_s)",
        "reference_time_s": reference_time_s,
        "offset_sigma_s": spec.offset_s,
        "drift_sigma_ppm": spec.drift_ppm,
        "sensors": {
            sid: {
                "offset_s": off,
                "drift_ppm": ppm,
                "given": sid in spec.given,
                "late_at_pass_s": {
                    name: [float(t - clock_stamps(t, off, ppm, reference_time_s)) for t in span]
                    for name, span in pass_spans.items()
                },
            }
            for sid, (off, ppm) in clocks.items()
        },
    }
