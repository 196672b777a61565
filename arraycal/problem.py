"""One estimation problem, built once: the unknowns' layout, the blocks of samples, the
pass-indexed noise figures, the priors, the bounds and which unknowns are free.

The solver (``arraycal.estimate``), the posterior covariance (``arraycal.covariance``) and the
Fisher prediction (``arraycal.fisher``) all take a ``Problem``: a new nuisance parameter added
here is part of the planner's prediction too. Priors come from the equipment's figures
(``arraycal.noise``) and the layout; bounds are the paper's, generalised.
"""

import warnings
from dataclasses import dataclass, field

import numpy as np

from .nlp import DRIFT, N_BLOCK, N_BLOCK_CLOCK, N_SENSOR, TAU, Unknowns, kept, make_blocks
from .noise import ASSUMED_SENSOR_NT

CLOCK_OFFSET_BOUND_S = 20.0  # an own clock's offset within +-20 s of the navigation's
CLOCK_DRIFT_BOUND = 1e-3  # ... and its drift within +-1000 ppm


@dataclass(frozen=True)
class Clock:
    """An own clock in one pass: its name (the layout's), the pass's index, the ids of the
    sensors on it and the reference time (s, lag-corrected sensor time) of its drift."""

    name: str
    pass_index: int
    sensors: tuple
    t_ref: float


@dataclass
class Problem:
    """The unknowns ``x`` (``unknowns.n``,) of an estimate and everything fixed about them.

    ``blocks``: one per (sensor, pass) with samples, ``by_sensor`` the blocks of each sensor;
    ``pass_noise``: the ``NoiseSpec`` of each pass (by pass index), ``pass_monitor``: whether a
    monitor's fluctuation is subtracted in it; ``mean`` and ``sigma``: the
    prior (sigma inf where there is none); ``lower``, ``upper``: bounds; ``free``: the unknowns
    estimated (the others are held at their prior mean); ``clocks``: the own clocks, one
    ``Clock`` per pass they log in (``unknowns.clock(c)`` their offset and drift)."""

    unknowns: Unknowns
    blocks: list
    by_sensor: list
    pass_noise: list
    pass_monitor: list
    mean: np.ndarray
    sigma: np.ndarray
    lower: np.ndarray
    upper: np.ndarray
    free: np.ndarray
    clocks: list = field(default_factory=list)

    @classmethod
    def build(
        cls,
        observations,
        settings,
        *,
        layout=None,
        sensor_ids=None,
        clock_reference=None,
        drift=True,
    ):
        """The problem of ``observations`` (a list of ``prepare.Observations``, one block each)
        under ``settings`` (``SolveSettings``, already ``effective()``); the ``layout``'s
        positions and sigmas are the position prior where ``settings.layout_prior``, and its
        ``clock`` says which sensors log on a clock of their own (where ``settings.time_offset``:
        each own clock's offset and, with ``drift``, its drift are unknowns per pass, and its
        sensors' monitor fluctuation is taken at their corrected times: ``arraycal.nlp``).
        ``clock_reference`` maps (clock name, pass name) to the drift's reference time (s;
        default: the mean time of the clock's samples in the pass). ``sensor_ids`` orders the
        sensors (default: as they first appear)."""
        ids = list(sensor_ids or dict.fromkeys(o.sensor_id for o in observations))
        pass_names = list(dict.fromkeys(o.pass_name for o in observations))
        # what a pass says of its equipment is on each of its observations: read it once here
        first = [next(o for o in observations if o.pass_name == p) for p in pass_names]
        pass_noise = [o.noise for o in first]
        pass_monitor = [o.has_monitor for o in first]
        clock_of = own_clocks(layout, ids) if settings.time_offset else {}
        keys = list(
            dict.fromkeys(
                (clock_of[o.sensor_id], pass_names.index(o.pass_name))
                for o in observations
                if o.sensor_id in clock_of
            )
        )
        width = N_BLOCK_CLOCK if keys and drift else N_BLOCK
        unk = Unknowns(ids, pass_names, len(observations), clocks=keys, width=width)
        reference = {}
        for c, (name, j) in enumerate(keys):
            given = (clock_reference or {}).get((name, pass_names[j]))
            times = [
                o.time_s
                for o in observations
                if clock_of.get(o.sensor_id) == name and o.pass_name == pass_names[j]
            ]
            reference[c] = float(np.mean(np.concatenate(times))) if given is None else given
        blocks = make_blocks(observations, unk, clock_of, reference)
        by_sensor = [[b for b in blocks if b.sensor == k] for k in range(len(ids))]
        clocks = [
            Clock(
                name,
                j,
                tuple(sid for sid in ids if clock_of.get(sid) == name),
                reference[c],
            )
            for c, (name, j) in enumerate(keys)
        ]
        if len(set(n.moment_rel for n in pass_noise)) > 1:
            warnings.warn(
                "the passes give different [noise] moment_rel; the coil moment's prior is the "
                f"first pass's ({pass_noise[0].moment_rel})",
                stacklevel=3,
            )
        mean, sigma = np.zeros(unk.n), np.full(unk.n, np.inf)
        # the first block of a sensor (of a pass) gives its priors: reversed, so it is set last
        for b in reversed(blocks):
            reading = reading_sigma(pass_noise[b.pass_index], pass_monitor[b.pass_index])
            sigma[b.z_index] = block_prior_sigma(
                pass_noise[b.pass_index],
                background_nT=np.hypot(
                    background_sigma(reading, b.obs.n_off), b.obs.background_extra_nT
                ),
                own_clock=b.clock is not None,
                width=width,
            )
        if settings.layout_prior and layout is not None:
            row = layout.index()
            for k, sid in enumerate(ids):
                sh, sz = layout.sigma_hz_m[row[sid]] if sid in row else (np.nan, np.nan)
                if np.isfinite(sh) and np.isfinite(sz):
                    mean[unk.sensor(k)[:3]] = layout.pose[row[sid], :3]
                    sigma[unk.sensor(k)[:3]] = [sh, sh, sz]
        lower, upper = _bounds(unk, by_sensor)
        free = _free(unk, settings, blocks) & (sigma > 0)
        return cls(
            unk,
            blocks,
            by_sensor,
            pass_noise,
            pass_monitor,
            mean,
            sigma,
            lower,
            upper,
            free,
            clocks,
        )

    @property
    def sensor_ids(self):
        return self.unknowns.sensor_ids

    @property
    def pass_names(self):
        return self.unknowns.pass_names

    def reading_sigma(self, j):
        """Pass j's reading noise, nT (``reading_sigma``)."""
        return reading_sigma(self.pass_noise[j], self.pass_monitor[j])

    def block_rows(self, k):
        """Indices into ``blocks`` of sensor k's blocks (the order of ``by_sensor[k]``)."""
        return [i for i, b in enumerate(self.blocks) if b.sensor == k]

    def sensor_reading_sigma(self, k):
        """Sensor k's reading noise as its first pass gives it, nT (None: to be estimated)."""
        return self.reading_sigma(self.by_sensor[k][0].pass_index)


def reading_sigma(noise, has_monitor):
    """1-sigma per axis (nT) of a reading less the model at the true pose, navigation noise
    aside: the sensor's noise and, where a monitor's fluctuation is subtracted, the monitor's
    (None where ``noise`` does not give the sensor's: it is estimated)."""
    s = noise.sensor_nT
    if s is None or not has_monitor:
        return s
    return float(np.hypot(s, noise.monitor_nT))


def background_sigma(reading_nT, n_off):
    """Prior 1-sigma (nT) of a block's background error: the reading noise over sqrt(n_off)."""
    noise = reading_nT if reading_nT is not None else ASSUMED_SENSOR_NT
    return noise / np.sqrt(max(n_off, 1))


def block_prior_sigma(
    noise, *, background_nT, sigma_hz_m=(np.nan, np.nan), own_clock=False, width=N_BLOCK
):
    """Prior 1-sigma (20,) of one block's unknowns (``arraycal.nlp``): the layout's on
    position (``sigma_hz_m``: horizontal, vertical; inf where not finite), none on attitude,
    the equipment's (``noise``, a ``NoiseSpec``) on self-calibration, moment scale and the
    pass's biases and clock offset (an ``own_clock``'s offset where the block logs on one),
    ``background_nT`` on the background error. With ``width`` N_BLOCK_CLOCK (21,): the drift
    after the clock offset, the own clock's prior (none for the zero held on the navigation's
    clock)."""
    sig = np.full(width, np.inf)
    sh, sz = sigma_hz_m
    if np.isfinite(sh) and np.isfinite(sz):
        sig[:3] = [sh, sh, sz]
    sig[6:N_SENSOR] = [noise.sensor_scale_rel] * 3 + [
        np.radians(noise.sensor_orthogonality_deg)
    ] * 3
    sig[N_SENSOR] = noise.moment_rel
    h, a = np.radians(noise.nav_heading_bias_deg), np.radians(noise.nav_attitude_bias_deg)
    sig[N_SENSOR + 1 : TAU] = [h, a, a]
    sig[TAU] = noise.sensor_clock_offset_s if own_clock else noise.time_offset_s
    if width == N_BLOCK_CLOCK and own_clock:
        sig[DRIFT] = 1e-6 * noise.sensor_clock_drift_ppm
    sig[kept(width) :] = background_nT
    return sig


def own_clocks(layout, ids):
    """{sensor id: its own clock's name} of the sensors ``ids`` that the ``layout`` says log
    on a clock other than the navigation's (none without a layout or its ``clock`` column)."""
    if layout is None or getattr(layout, "clock", None) is None:
        return {}
    row = layout.index()
    return {
        sid: layout.clock[row[sid]]
        for sid in ids
        if sid in row and layout.clock[row[sid]] is not None
    }


def _free(unk, settings, blocks):
    free = np.ones(unk.n, bool)
    free[unk.offsets :] = settings.background_offset
    for k in range(len(unk.sensor_ids)):
        free[unk.sensor(k)[6:]] = settings.self_calibration
    free[unk.moment] = settings.moment_scale
    # a pass's clock offset where some sensor logs on the navigation's clock in it
    on_pass_clock = {b.pass_index for b in blocks if b.clock is None}
    for j in range(len(unk.pass_names)):
        idx = unk.passes(j)
        free[idx[:3]] = settings.nav_bias
        free[idx[3]] = settings.time_offset and j in on_pass_clock
    for c in range(len(unk.clocks)):
        idx = unk.clock(c)
        free[idx[0]] = settings.time_offset
        free[idx[1]] = settings.time_offset and unk.width == N_BLOCK_CLOCK  # and a prior > 0
    if unk.width == N_BLOCK_CLOCK:
        free[unk.no_drift] = False
    return free


def _bounds(unk, by_sensor):
    """The paper's bounds, generalised: positions within 60 m of the tracks, below the coil."""
    lo, hi = np.empty(unk.n), np.empty(unk.n)
    for k, bs in enumerate(by_sensor):
        cp = np.concatenate([b.obs.coil_pose for b in bs])
        xy_lo, xy_hi = cp[:, :2].min(axis=0) - 60.0, cp[:, :2].max(axis=0) + 60.0
        ztop = cp[:, 2].min() - 1.0
        idx = unk.sensor(k)
        lo[idx] = [xy_lo[0], xy_lo[1], ztop - 300.0, -2 * np.pi, -np.pi / 2, -1.5 * np.pi] + [
            -0.05
        ] * 6
        hi[idx] = [xy_hi[0], xy_hi[1], ztop, 4 * np.pi, np.pi / 2, 1.5 * np.pi] + [0.05] * 6
    lo[unk.moment], hi[unk.moment] = -0.2, 0.2
    lo[unk.offsets :], hi[unk.offsets :] = -100.0, 100.0  # nT
    for j in range(len(unk.pass_names)):
        idx = unk.passes(j)
        lo[idx] = [-np.radians(10)] * 3 + [-2.0]
        hi[idx] = [np.radians(10)] * 3 + [2.0]
    for c in range(len(unk.clocks)):
        lo[unk.clock(c)] = [-CLOCK_OFFSET_BOUND_S, -CLOCK_DRIFT_BOUND]
        hi[unk.clock(c)] = [CLOCK_OFFSET_BOUND_S, CLOCK_DRIFT_BOUND]
    if unk.width == N_BLOCK_CLOCK:
        lo[unk.no_drift] = hi[unk.no_drift] = 0.0
    return lo, hi
