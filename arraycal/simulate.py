"""The full-system simulator (paper section 3): true motion, coil field, every error, pass data.

``simulate(scenario, config, seed)`` returns the passes as they would come off the boat (the file
contract's content, in memory) and the truth. The coil field comes from ``arraycal.model``, the
same forward model the solver fits. The real sea's departures from the paper's error model
(sensor drift and tilt creep, a monitor's transfer, own clocks) come from ``arraycal.realism``,
each drawn from a random stream of its own.
"""

from dataclasses import dataclass, field

import numpy as np

from . import realism
from .data import Layout, Nav, Pass, Series
from .frames import pose_m_deg
from .model import as_components, measurement, world2sensor
from .noise import NoiseSpec


@dataclass
class Truth:
    """What the simulator drew: sensor poses (K, 6) m/rad, per-sensor errors, navigation biases."""

    ids: list
    pose: np.ndarray
    sensor_errors: dict  # id -> {"scale", "nonorth", "linearity"} arrays (3,)
    nav_bias_rad: dict  # pass name -> (heading, pitch, roll) bias, rad
    moment_scale: float
    # the real sea's departures (``arraycal.realism``), as truth.json writes them (m, deg, s,
    # nT): "offset_drift", "tilt_creep", "monitor", "clocks"; only those the scenario has
    sea: dict = field(default_factory=dict)


def simulate(scenario, config=None, seed=0, noise_seed=None, *, day_s=None):
    """Simulate every pass of ``scenario`` in configuration ``config`` (name or Config).

    Returns ``(passes, truth, layout)``: a list of ``Pass``, the ``Truth`` and the nominal
    ``Layout`` (truth plus the scenario's layout errors). Deterministic for a given seed.

    ``seed`` draws everything. With ``noise_seed``, ``seed`` draws only what belongs to the
    array (sensor errors, coil moment, nominal layout) and ``(seed, noise_seed)`` the passes:
    surveys of one array sailed on different days, such as a first pass and its follow-up.

    With ``day_s`` (s), each pass is drawn as a day's sailing whose lines come one at a time
    (line by line, ``arraycal.nextline``): the same pass with further legs appended keeps every
    sample before them (the coil-off track after its last line aside: the boat then sails to
    the next line). The model is the same; the draws differ: the navigation biases are the
    default's (the first draw of the pass), every other noise (speed jitter, navigation noise,
    the fluctuation, each sensor's noise, the monitor's) comes from a stream of its own in time
    order, and the fluctuation's drift runs from its start to its end value over ``day_s`` from
    the pass's start (the default: over the pass), going on at that rate beyond. Only the
    paper's sea: a scenario with sensor drift, tilt creep or a distant monitor is refused
    (ValueError).
    """
    cfg = scenario.config(config) if not hasattr(config, "nav") else config
    rng = np.random.default_rng(seed)
    s = scenario
    errors, moment_scale = _draw_array(rng, s, cfg)
    layout = None if noise_seed is None else _nominal_layout(rng, s)
    pass_rng = rng if noise_seed is None else np.random.default_rng([seed, noise_seed])
    sea = _Sea(s, seed, noise_seed)
    if day_s is not None and (
        s.sensor_drift.offset or s.sensor_drift.creep or not s.monitor_transfer.identity
    ):
        raise ValueError(
            "day_s: only for the paper's sea (no sensor drift, creep, distant monitor)"
        )
    passes, biases = [], {}
    for j, plan in enumerate(s.passes):
        bias = np.radians(
            [cfg.nav.heading_bias_deg, cfg.nav.attitude_bias_deg, cfg.nav.attitude_bias_deg]
        ) * _unit_draw(pass_rng, s.bias_distribution, 3)
        biases[plan.name] = bias
        streams = None if day_s is None else _DayStreams(seed, noise_seed, j, day_s)
        passes.append(
            _simulate_pass(
                pass_rng,
                s,
                cfg,
                plan,
                errors=errors,
                bias=bias,
                moment_scale=moment_scale,
                sea=sea,
                streams=streams,
            )
        )
    truth = Truth(
        list(s.sensor_ids), s.sensor_pose.copy(), errors, biases, moment_scale, sea.doc(s)
    )
    return passes, truth, layout if layout is not None else _nominal_layout(rng, s)


class _DayStreams:
    """The random streams of a pass drawn as a growing day (``simulate``'s ``day_s``): one per
    noise, each drawn in time order, so a longer pass's draws begin with a shorter one's."""

    JITTER, NAV, FLUCTUATION, DRIFT, MONITOR, SENSOR = range(6)

    def __init__(self, seed, noise_seed, index, day_s):
        self.key = [seed, 0 if noise_seed is None else noise_seed, 1501, index]
        self.day_s = float(day_s)

    def rng(self, *tag):
        return np.random.default_rng(self.key + list(tag))


class _Sea:
    """The real sea's streams and what was drawn from them (``arraycal.realism``)."""

    def __init__(self, s, seed, noise_seed):
        self.drift_rng = realism.stream(seed, noise_seed, realism.OFFSET_DRIFT)
        self.creep_rng = realism.stream(seed, noise_seed, realism.TILT_CREEP)
        self.monitor_rng = realism.stream(seed, noise_seed, realism.MONITOR)
        spec = s.sensor_clocks
        self.reference_s = (
            s.passes[0].start_time_s if spec.reference_time_s is None else spec.reference_time_s
        )
        # the clocks belong to the array: drawn from the seed alone
        clock_rng = realism.stream(seed, None, realism.CLOCKS)
        self.clocks = realism.draw_clocks(spec, clock_rng, s.sensor_ids)
        self.drift, self.creep, self.spans = {}, {}, {}

    def doc(self, s):
        out = {}
        if self.drift:
            out["offset_drift"] = realism.drift_doc(s.sensor_drift, self.drift)
        if self.creep:
            out["tilt_creep"] = realism.creep_doc(s.sensor_drift, self.creep)
        if not s.monitor or not s.monitor_transfer.identity:
            out["monitor"] = realism.monitor_doc(s.monitor, s.monitor_transfer)
        if self.clocks:
            out["clocks"] = realism.clocks_doc(
                s.sensor_clocks, self.clocks, self.reference_s, self.spans
            )
        return out


def nominal_layout(scenario, config=None, seed=0):
    """The nominal ``Layout`` that ``simulate(scenario, config, seed, noise_seed=...)`` writes,
    without simulating a pass: what the crew believes before the first survey."""
    cfg = scenario.config(config) if not hasattr(config, "nav") else config
    rng = np.random.default_rng(seed)
    _draw_array(rng, scenario, cfg)
    return _nominal_layout(rng, scenario)


def array_around(layout, attitude_rad, rng):
    """True sensor poses (K, 6) m/rad drawn around the nominal ``layout`` within its sigmas:
    east and north each from N(nominal, sigma_h_m^2), the height from N(nominal, sigma_z_m^2);
    the attitude the layout's where it has one, else ``attitude_rad`` (K, 3). A simulated
    array the crew's layout describes truthfully, for ``simulate`` as the scenario's sensors."""
    sig = np.asarray(layout.sigma_hz_m, float)
    if not np.all(np.isfinite(sig)):
        raise ValueError("the layout gives no sigma_h_m / sigma_z_m for every sensor")
    k = len(layout.ids)
    pose = np.array(layout.pose, float)
    pose[:, :2] += sig[:, :1] * rng.standard_normal((k, 2))
    pose[:, 2] += sig[:, 1] * rng.standard_normal(k)
    pose[:, 3:] = np.where(np.isfinite(pose[:, 3:]), pose[:, 3:], attitude_rad)
    return pose


def _draw_array(rng, s, cfg):
    """What belongs to the array, drawn first from ``rng``: each sensor's axis errors and the
    coil's moment scale (the nominal layout is drawn next, by ``_nominal_layout``)."""
    errors = {sid: _draw_sensor_errors(rng, cfg.mag, s) for sid in s.sensor_ids}
    return errors, 1.0 + s.moment_error_rel * rng.standard_normal()


_UNIT_SD = {"gaussian": 1.0, "uniform": 1 / np.sqrt(3), "sign": 1.0}  # of _unit_draw


_unit_draw = realism.unit_draw  # n draws of unit scale: gaussian, uniform in +-1 or sign


def _draw_sensor_errors(rng, mag, s):
    d = s.sensor_error_distribution
    return {
        "scale": mag.scale_rel * _unit_draw(rng, d, 3),
        "nonorth": np.radians(mag.orthogonality_deg) * _unit_draw(rng, d, 3),
        "linearity": mag.linearity_rel * _unit_draw(rng, d, 3),
    }


def _timeline(plan):
    t, out = plan.start_time_s, []
    for leg in plan.legs:
        out.append((t, t + leg.duration_s, leg))
        t += leg.duration_s
    return out


def true_coil_track(plan, times, rng_jitter):
    """True coil pose (N, 6) m/rad and coil-on flag (N,) at ``times`` for a pass plan.

    ``rng_jitter`` maps a leg index to its speed-jitter draws (per jitter interval).
    """
    times = np.asarray(times, float)
    pose = np.zeros((times.size, 6))
    on = np.zeros(times.size, bool)
    legs = _timeline(plan)
    line_legs = [k for k, (_, _, leg) in enumerate(legs) if leg.coil_on]
    for k, (t0, t1, leg) in enumerate(legs):
        last = k == len(legs) - 1
        sel = (times >= t0) & ((times < t1) | (last & (times <= t1)))
        if leg.coil_on:
            sel |= (times >= t0) & (times <= t1)  # a line includes both its end epochs
            u = times[sel] - t0
            pose[sel] = _line_pose(leg, u, rng_jitter[k])
            on[sel] = True
        else:
            # coil off: transit in a straight line from the previous line's end to the next start
            prev = [j for j in line_legs if j < k]
            nxt = [j for j in line_legs if j > k]
            a = (
                _line_pose(
                    legs[prev[-1]][2],
                    np.array([legs[prev[-1]][2].duration_s]),
                    rng_jitter[prev[-1]],
                )[0]
                if prev
                else None
            )
            b = _line_pose(legs[nxt[0]][2], np.zeros(1), rng_jitter[nxt[0]])[0] if nxt else None
            a = b if a is None else a
            b = a if b is None else b
            f = ((times[sel] - t0) / (t1 - t0))[:, None]
            p = a + f * (b - a)
            p[:, 3] = b[3]
            p[:, 4:] = 0.0
            pose[sel] = np.where(on[sel, None], pose[sel], p)
    return pose, on


def _line_pose(leg, u, jitter):
    start, end = np.asarray(leg.start_m), np.asarray(leg.end_m)
    length = np.linalg.norm(end - start)
    direction = (end - start) / length
    dt = leg.speed_jitter_interval_s
    # progress: nominal speed plus a piecewise-constant speed jitter, integrated
    k = np.clip(np.floor(u / dt).astype(int), 0, len(jitter) - 1)
    cum = np.concatenate([[0.0], np.cumsum(jitter) * dt])
    s = length / leg.duration_s * u + cum[k] + jitter[k] * (u - k * dt)
    pos = start + s[:, None] * direction
    for axis, amp, period in leg.offset_sines:
        pos[:, int(axis)] += amp * np.sin(2 * np.pi * u / period)
    heading = leg.bearing_deg if leg.heading_deg is None else leg.heading_deg
    att = [
        heading + _sines(leg.heading_sines, u),
        _sines(leg.pitch_sines, u),
        _sines(leg.roll_sines, u),
    ]
    return np.column_stack([pos, np.radians(np.column_stack(att))])


def _sines(sines, u):
    return sum((a * np.sin(2 * np.pi * u / p) for a, p in sines), np.zeros_like(u))


def _simulate_pass(rng, s, cfg, plan, *, errors, bias, moment_scale, sea, streams=None):
    legs = _timeline(plan)
    t_start, t_end = legs[0][0], legs[-1][1]
    sea.spans[plan.name] = (t_start, t_end)
    day = streams is not None

    def stream(tag, *more):  # the default draws everything from ``rng`` in turn
        return streams.rng(tag, *more) if day else rng

    jit = stream(_DayStreams.JITTER)
    jitter = {
        k: leg.speed_jitter_mps
        * jit.uniform(-1, 1, int(np.ceil(leg.duration_s / leg.speed_jitter_interval_s)) + 1)
        if leg.coil_on
        else None
        for k, (_, _, leg) in enumerate(legs)
    }

    def grid(rate):
        return t_start + np.arange(int(round((t_end - t_start) * rate)) + 1) / rate

    # navigation as recorded: truth plus noise and constant biases (paper Table 1)
    t_nav = grid(cfg.nav_hz)
    pose, on = true_coil_track(plan, t_nav, jitter)
    nd = s.noise_distribution
    n = t_nav.size
    nav_sd = [cfg.nav.position_noise_m] * 3 + list(
        np.radians([cfg.nav.heading_noise_deg] + [cfg.nav.attitude_noise_deg] * 2)
    )
    if day:  # in time order
        noise = _unit_draw(stream(_DayStreams.NAV), nd, 6 * n).reshape(n, 6) * nav_sd
    else:
        noise = np.column_stack([sd * _unit_draw(rng, nd, n) for sd in nav_sd])
    nav_pose = pose + noise
    nav_pose[:, 3:] += bias
    nav = Nav(t_nav, nav_pose, np.where(on, s.current_A, 0.0))

    # geomagnetic fluctuation: drift plus a random value held over each sensor sample interval
    dt_s = 1.0 / cfg.sensor_hz
    n_int = int(round((t_end - t_start) / dt_s)) + 2
    hold = s.random_nT * stream(_DayStreams.FLUCTUATION).uniform(-1, 1, (n_int, 3))
    drift_rng = stream(_DayStreams.DRIFT)
    d0, d1 = drift_rng.uniform(*s.drift_start_nT, 3), drift_rng.uniform(*s.drift_end_nT, 3)
    span_s, most = (streams.day_s, np.inf) if day else (t_end - t_start, 1.0)

    def fluctuation(t, hold=hold, before=0):
        # ``before`` rows of ``hold`` are for the intervals before the pass
        k = np.clip(np.ceil((t - t_start) / dt_s - 1e-9).astype(int) + before, 0, len(hold) - 1)
        f = np.clip((t - t_start) / span_s, 0, most)[:, None]
        return d0 + f * (d1 - d0) + hold[k]

    # seabed sensors: each stamp is the mean over the preceding interval (lag dt/2) or a snapshot
    t_stamp = grid(cfg.sensor_hz)
    m = s.averaging_substeps if s.sensor_averaging else 1
    offsets = -dt_s + (np.arange(m) + 0.5) * dt_s / m if s.sensor_averaging else np.zeros(1)
    t_sub = (t_stamp[:, None] + offsets[None, :]).ravel()
    coil_pose, coil_on = true_coil_track(plan, t_sub, jitter)
    ampere_turns = np.where(coil_on, s.coil.turns * s.current_A * moment_scale, 0.0)
    geo = as_components(s.stable_enu_nT + fluctuation(t_sub))
    ids, poses = s.sensor_ids, s.sensor_pose_in(plan.name)
    drift = creep = None
    if s.sensor_drift.offset:
        drift = realism.draw_offset_drift(s.sensor_drift, sea.drift_rng, t_stamp, len(ids))
        sea.drift[plan.name] = dict(zip(ids, drift))
    if s.sensor_drift.creep:
        creep = realism.draw_tilt_creep(s.sensor_drift, sea.creep_rng, len(ids))
        sea.creep[plan.name] = _creep_truth(s, poses, creep, (t_start, t_end))
    sensors = {}
    for k, (sid, p) in enumerate(zip(ids, poses)):
        e = errors[sid]
        pose = (
            list(p)
            if creep is None
            else realism.crept_pose(p, creep[k], t_sub, (t_start + t_end) / 2)
        )
        reading = np.column_stack(
            measurement(
                pose,
                as_components(coil_pose),
                s.coil,
                ampere_turns,
                field_world=geo,
                scale=e["scale"],
                nonorth=e["nonorth"],
                linearity=e["linearity"],
                full_scale_nT=s.full_scale_nT,
            )
        )
        reading = reading.reshape(t_stamp.size, m, 3).mean(axis=1)
        if drift is not None:
            reading += drift[k][2]  # the offset's drift, in the sensor's axes
        noise_rng = stream(_DayStreams.SENSOR, k)
        reading += cfg.mag.noise_nT * _unit_draw(noise_rng, nd, reading.size).reshape(reading.shape)
        if sid in sea.clocks:  # a sensor on its own clock
            stamps = realism.clock_stamps(t_stamp, *sea.clocks[sid], sea.reference_s)
        else:
            # the seabed sensors' clock may run off the navigation (GNSS) clock by clock_offset_s
            stamps = t_stamp + s.clock_offset_s
        sensors[sid] = Series(stamps, reading)

    monitor = None
    if s.monitor:
        # the monitor stamps the true (centre) time of its samples
        t_mon = grid(cfg.monitor_hz) - (dt_s / 2 if s.sensor_averaging else 0.0)
        t_mon = t_mon[t_mon >= t_start]
        b = s.stable_enu_nT + fluctuation(t_mon)
        mon_rng = stream(_DayStreams.MONITOR)
        noise = s.monitor_noise_nT * _unit_draw(mon_rng, s.monitor_noise_distribution, b.size)
        b += noise.reshape(b.shape)
        if not s.monitor_transfer.identity:  # a distant monitor: its record replaced
            t_mon, b = _distant_monitor(
                s,
                t_mon,
                noise.reshape(b.shape),
                sea.monitor_rng,
                fluctuation=fluctuation,
                hold=hold,
                span=(t_start, t_end, dt_s),
            )
        monitor = Series(t_mon, b)
    lag = dt_s / 2 if s.sensor_averaging else 0.0
    noise = NoiseSpec(
        nav_position_m=cfg.nav.position_noise_m,
        nav_heading_deg=cfg.nav.heading_noise_deg,
        nav_attitude_deg=cfg.nav.attitude_noise_deg,
        nav_heading_bias_deg=cfg.nav.heading_bias_deg,
        nav_attitude_bias_deg=cfg.nav.attitude_bias_deg,
        sensor_nT=cfg.mag.noise_nT,
        monitor_nT=s.monitor_noise_nT * _UNIT_SD[s.monitor_noise_distribution],
        sensor_scale_rel=cfg.mag.scale_rel,
        sensor_orthogonality_deg=cfg.mag.orthogonality_deg,
        moment_rel=s.moment_error_rel or 0.01,
        time_offset_s=1.0,
    )
    return Pass(plan.name, s.coil, nav, sensors, monitor, sensor_lag_s=lag, noise=noise)


def _distant_monitor(s, t_mon, noise, rng, *, fluctuation, hold, span):
    """The monitor's stamps and record (ENU, nT) through the scenario's transfer, for a pass
    ``span`` = (start s, end s, fluctuation interval s) whose fluctuation is ``hold`` (held over
    each interval) plus the drift. Instantaneous samples (at ``t_mon``) keep their ``noise``
    (N, 3), the clean record's draws; interval means draw theirs from ``rng``, after the
    fluctuation of the intervals beyond the pass that the lag or the intervals reach."""
    tr = s.monitor_transfer
    t_start, t_end, dt_s = span
    stamps, at = realism.monitor_times(tr, t_mon, t_start_s=t_start, t_end_s=t_end, dt_s=dt_s)
    before = max(0, int(np.ceil((t_start - at.min()) / dt_s)) + 1)
    after = max(0, int(np.ceil((at.max() - t_end) / dt_s)) + 1)
    ext = np.vstack(
        [
            s.random_nT * rng.uniform(-1, 1, (before, 3)),
            hold,
            s.random_nT * rng.uniform(-1, 1, (after, 3)),
        ]
    )
    d = fluctuation(at.ravel(), ext, before).reshape(at.shape + (3,))
    b = s.stable_enu_nT + realism.monitor_values(tr, d)
    if tr.interval_s > 0:
        noise = s.monitor_noise_nT * _unit_draw(rng, s.monitor_noise_distribution, b.size).reshape(
            b.shape
        )
    return stamps, b + noise


def _creep_truth(s, poses, rates, span):
    """truth.json's record of one pass's tilt creep (m, deg, nT) per sensor, for its poses (K, 6)
    and creep rates (K, 2) rad/s over ``span`` = (start, end) s."""
    t_start, t_end = span
    t_mid = (t_start + t_end) / 2
    out = {}
    for sid, p, r in zip(s.sensor_ids, poses, rates):
        ends = [np.array(realism.crept_pose(p, r, t, t_mid), float) for t in (t_start, t_end)]
        main = [np.array(world2sensor(list(q), list(s.stable_enu_nT)), float) for q in ends]
        out[sid] = {
            "pitch_deg_per_h": float(np.degrees(r[0]) * 3600),
            "roll_deg_per_h": float(np.degrees(r[1]) * 3600),
            "mid_time_s": t_mid,
            "pose_at_start_m_deg": pose_m_deg(ends[0]),
            "pose_at_end_m_deg": pose_m_deg(ends[1]),
            "main_field_change_nT": main[1] - main[0],
        }
    return out


def _nominal_layout(rng, s):
    lay = s.layout
    k = len(s.sensor_ids)
    pose = s.sensor_pose.copy()
    pose[:, :2] += lay.get("error_h_m", 0.0) * rng.standard_normal((k, 2))
    pose[:, 2] += lay.get("error_z_m", 0.0) * rng.standard_normal(k)
    if not lay.get("attitude_known", False):
        pose[:, 3:] = np.nan
    sig = np.column_stack(
        [np.full(k, lay.get("sigma_h_m", np.nan)), np.full(k, lay.get("sigma_z_m", np.nan))]
    )
    layout = Layout(list(s.sensor_ids), pose, sig)
    if s.sensor_clocks.own:
        # the crew knows which loggers keep their own clock: the layout's ``clock`` (each such
        # sensor's own id, None for the navigation's clock), written as layout.csv's column
        layout.clock = [sid if sid in s.sensor_clocks.own else None for sid in s.sensor_ids]
    return layout
