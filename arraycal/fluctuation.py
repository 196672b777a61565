"""Each pass's backgrounds and geomagnetic fluctuation, from every sensor at once and the monitor.

The reading of sensor k at time t (sensor axes, nT) is::

    y_k(t) = coil_k(t) + M_k d(t) + g_k(t) + noise

- ``g_k``, the sensor's background (the main field in its axes plus its offset), is smooth in
  time but not constant: offsets drift and random-walk, a tilt creep of 0.01 deg turns 50,000 nT
  into a 9 nT change. It is taken as the piecewise-linear function through the means of the
  coil-off windows (knots at the windows' mean times, constant beyond the first and the last):
  exact for a linear drift, a bridge error between windows otherwise, which is measured (each
  interior window predicted from its neighbours) and reported as ``Drift``.
- ``d``, the geomagnetic fluctuation, is one field over an array a few hundred metres wide;
  ``M_k`` (3 x 3) turns it into sensor k's axes (its attitude and its axis errors). The same
  piecewise-linear detrending through the windows is applied to ``d``: what is left of it
  is the fast part, which no background can follow.
- a monitor, where there is one, is one more observation of ``d``: the fluctuation it records
  is ``gain`` times the array's, ``lag_s`` earlier (``Transfer``, estimated: the lag by a search
  of the least-squares cost, the gain from the solved attitudes, each with its prior).

For fixed M_k and coil model the fluctuation is linear: at each epoch it is the weighted
least-squares solution over the sensors (and the monitor), and M_k, for a fixed d, a 3 x 3
least-squares fit: alternated, with Huber weights, a sensor close under the coil weighted down
by its modelled coil field (``COIL_MODEL_REL`` of it counts as noise) or, before any pose is
known, by its residuals. The fluctuation subtracted from sensor k leaves sensor k out (its own
noise is then independent of it); its variance is carried into the weights as a monitor's noise.
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from .array_monitor import HUBER, alternate, subsample
from .backgrounds import backgrounds, first_noise, piecewise, window_means, window_value
from .frames import world2body
from .lag import excess_variance, lag_fit, maps_fit, maps_misfit, monitor_ref, regress
from .model import as_components, measurement
from .noise import TransferPrior
from .passgrid import Backgrounds, at_windows, departures, each_sensor, on_one_time_base
from .prepare import MIN_BACKGROUND_SAMPLES, in_gap, interpolate_nav, memory_key

COIL_MODEL_REL = 0.02  # share of the modelled coil field counted as noise in the array's estimate
MIN_ARRAY = 6  # sensors, at least, for the array to be its own (benchmarks/own_monitor.py)


@dataclass
class Transfer:
    """How a monitor's fluctuation reaches the array: the monitor records ``gain`` (per axis,
    monitor over array) times the array's fluctuation, ``lag_s`` earlier; ``matrix`` the full
    3 x 3 (array over monitor, geographic axes) once the attitudes are known; each with its
    1-sigma and its prior (``prior``); ``misfit_nT``: the rms per axis of what the monitor
    records that the array does not see, beyond the monitor's noise (NaN where the array cannot
    tell: fewer than MIN_ARRAY sensors)."""

    lag_s: float
    lag_sigma_s: float
    prior: TransferPrior = field(default_factory=TransferPrior)
    gain: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    gain_sigma: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    matrix: np.ndarray | None = None
    misfit_nT: float = np.nan

    @property
    def lag_determined(self):
        return _determined(self.lag_sigma_s, self.prior.lag_sigma_s)

    @property
    def gain_determined(self):
        return all(_determined(s, self.prior.gain_sigma) for s in self.gain_sigma)


def _determined(sigma, prior):
    return bool(np.isfinite(sigma) and sigma < 0.7 * prior)


@dataclass
class PassFluctuation:
    """What this stage found in one pass: ``source`` of the fluctuation ('monitor', 'array',
    'monitor+array' or 'none'), its 1-sigma error per axis (``noise_nT``, rms over the sensors'
    coil-on epochs), the monitor's ``transfer``, and per sensor id (at its samples, (n, 3)):
    the ``background`` to subtract from its readings and the fluctuation, either in geographic
    axes (``enu``: the model turns it by the sensor's attitude) or, where the attitudes are
    not yet known, in the sensor's axes (``fluctuation``: subtracted as it is); its ``drift``.
    ``note`` says what could not be done."""

    pass_name: str
    source: str
    noise_nT: float
    background: Backgrounds  # by id (``at``: at some of its samples); {} where there is none
    drift: dict
    enu: dict = field(default_factory=dict)
    fluctuation: dict = field(default_factory=dict)
    transfer: Transfer | None = None
    note: str = ""
    maps: dict = field(default_factory=dict)  # per sensor id, (3, 3): the monitor in its axes


@dataclass
class _Fluct:
    local: np.ndarray | None  # (K, T, 3) the fluctuation in each sensor's axes (``local_at``)
    source: str
    noise_nT: float
    enu: np.ndarray | None = None  # (K, T, 3) geographic, for the model to turn
    transfer: Transfer | None = None
    note: str = ""
    maps: np.ndarray | None = None  # (K, 3, 3) the monitor's record in each sensor's axes
    slow: np.ndarray | None = None  # (T, 3) the monitor's record that a background follows
    ref: np.ndarray | None = None  # (T, 3) the monitor's record at the lag, through ``maps``

    def local_at(self, at, k=None):
        """The fluctuation in the axes of sensor k (n, 3), or of every sensor (K, n, 3), at
        the epochs ``at`` (n,): ``local``'s, else the monitor's record through the maps, made
        where asked (the backgrounds read the windows' epochs alone: at every epoch, 400
        sensors' took 0.9 s and 290 MB a pass), else zero (none removed)."""
        if self.local is not None:
            return self.local[:, at] if k is None else self.local[k, at]
        if self.maps is None:
            return 0.0
        maps = self.maps if k is None else self.maps[k : k + 1]
        out = self.ref[at] @ maps.transpose(2, 0, 1).reshape(3, -1)  # (n, 3 K): one product
        out = out.reshape(len(out), -1, 3).swapaxes(0, 1)
        return out if k is None else out[0]


def estimate(p, *, tau=0.0, poses=None, clocks=None, lag=None):
    """The backgrounds and fluctuation of pass ``p`` (a ``Pass``), its sensors' times shifted by
    the clock offset ``tau`` (s). ``poses`` maps sensor ids to what a solve found (objects with
    ``pose`` (6,) m/rad and ``calibration`` (6,)): their coil field is then taken off every
    coil-on epoch, so that the sensors far from the coil watch the fluctuation while it sails,
    and their attitudes put it in geographic axes. Without, the monitor's record (through the
    prior transfer, at the lag that fits best) is the fluctuation, or with no monitor the
    sensors' coil-off epochs give it, in each sensor's axes. Fluctuation and backgrounds are
    estimated in turn, twice (once where the backgrounds come out constant from the monitor's
    fluctuation: the second would find the same). ``clocks`` maps a sensor on its own clock
    to its (offset s, drift, reference time s), applied to its times in place of ``tau`` (as
    ``prepare``'s).
    ``lag`` (s, and its sigma) the monitor's lag where already found at these times (it is
    searched from the coil-off epochs alone: the poses do not change it)."""
    if not any(s.time_s.size > 1 for s in p.sensors.values()):
        return PassFluctuation(p.name, "none", 0.0, {}, {}, note="no sensor data")
    g = on_one_time_base(p, tau, clocks)
    if g is None:
        return PassFluctuation(p.name, "none", 0.0, {}, {}, note="")
    k_n = len(g.ids)
    if p.monitor is not None:  # the backgrounds from the windows the monitor saw, at its lag
        offs = g.offs & _monitor_ok(p, g, lag[0] if lag else 0.0)[None, :]
        enough = (offs.sum(axis=1) >= MIN_BACKGROUND_SAMPLES).all()
        if lag is None and enough:  # from the coil-off epochs (spikes left out), first
            gw, cols = at_windows(g, offs)
            ok = _monitor_ok(p, g)
            bg, sigma = _window_means(gw, gw.offs)
            base, fast = _coil_off(gw, gw.y - bg, sigma, ok[cols])
            lag = lag_fit(p, g, ok, fast, w=base, cols=cols, prior=p.monitor_prior)
            offs = g.offs & _monitor_ok(p, g, lag[0])[None, :]
            enough = (offs.sum(axis=1) >= MIN_BACKGROUND_SAMPLES).all()
        if not enough:  # left to prepare to say
            return PassFluctuation(p.name, "none", 0.0, {}, {}, note="")
        g.offs = offs
    gw, cols = at_windows(g, g.offs)  # what the backgrounds and the monitor's maps read
    level, sigma = _window_means(gw, gw.offs, adjacent=np.diff(cols) == 1)
    curves = None  # the backgrounds: the window means (``level``), then their knots
    model = _Model(p, g, poses) if poses else None
    for turn in range(2):
        if p.monitor is None and k_n < MIN_ARRAY:
            f = _Fluct(
                None,
                "none",
                0.0,
                note=(
                    f"no monitor and {k_n} sensor(s): the array is too small to be its own "
                    f"monitor (it takes {MIN_ARRAY}, spread out); the geomagnetic fluctuation "
                    "is not removed"
                ),
            )
        elif poses:
            f, lag = _with_poses(
                p, g, departures(g, level, curves), sigma=sigma, model=model, lag=lag
            )
        elif p.monitor is not None:
            split = not clocks and k_n >= MIN_ARRAY
            f, lag = _from_monitor(
                p,
                g,
                departures(gw, level, curves),
                windows=(gw, cols),
                sigma=sigma,
                lag=lag,
                split=split,
            )
        else:
            f = _from_array(g, departures(g, level, curves), sigma)
        r = gw.y - f.local_at(cols)
        drift, sigma, curves = backgrounds(gw, r, sigma, constant=_where_it_has_data(g, f))
        if turn == 0 and f.source == "monitor" and not poses and all(map(_constant, drift)):
            break  # the maps fit departures from the window means: a constant changes none
    maps = None if f.slow is None else dict(zip(g.ids, f.maps))
    return PassFluctuation(
        p.name,
        f.source,
        f.noise_nT,
        Backgrounds(g, dict(zip(g.ids, curves)), f.slow, maps),
        dict(zip(g.ids, drift)),
        enu={} if f.enu is None else each_sensor(g, f.enu),
        fluctuation={} if f.enu is not None or f.source == "none" else each_sensor(g, f.local),
        transfer=f.transfer,
        note=f.note,
        maps={} if f.maps is None else dict(zip(g.ids, f.maps)),
    )


def _where_it_has_data(g, f):
    """For ``backgrounds``, a sensor k's constant background where none of its windows has
    epochs enough: the mean of its readings less the fluctuation ``f`` where it has data."""

    def constant(k):
        at = np.flatnonzero(g.have[k])
        return (g.y[k, at] - f.local_at(at, k)).mean(axis=0) if at.size else np.zeros(3)

    return constant


def _window_means(g, offs, adjacent=True):
    """Each sensor's mean over its epochs ``offs`` (K, 1, 3), and its first noise (K,), from
    the differences of its epochs that follow one another (``adjacent``, ``first_noise``)."""
    bg = np.stack([g.y[k][offs[k]].mean(axis=0) for k in range(len(g.ids))])[:, None, :]
    return bg, first_noise(g.y, offs, adjacent)


def _constant(d):
    return not np.any(d.rate_nT_per_h) and not d.bridge_nT > 0


def _from_monitor(p, g, u, *, windows, sigma, lag, split=True):
    """Before any pose is known: the monitor's record through the prior gain, at the ``lag``
    (s, and its sigma) that fits the sensors' coil-off epochs best (``estimate`` searches it);
    each sensor's map of it fitted to the departures ``u`` (K, C, 3) of its readings from their
    backgrounds at the coil-off windows' epochs (``windows``: the pass there and their indices,
    ``passgrid.at_windows``), less their window means (free of any slow drift)."""
    prior = p.monitor_prior
    ok = _monitor_ok(p, g, lag[0])
    gw, cols = windows
    base, fast = _coil_off(gw, u, sigma, ok[cols])
    ref = monitor_ref(p, g, ok, lag[0])
    ref_fast = np.nan_to_num(ref[cols] - window_value(gw.windows, ok[cols], ref[cols]))
    maps = maps_fit(fast, base, ref_fast)
    misfit = maps_misfit(fast, base, ref_fast, maps) if len(g.ids) >= MIN_ARRAY else np.nan
    # what a background would follow of the record (the line through its window means) goes
    # with the backgrounds, through the maps; the model turns the rest by each attitude. Turned
    # whole, the slow drift (tens of nT over a pass) told every attitude again, sample after
    # sample as if afresh, what its map took once from the fast part: a sensor's heading pulled
    # to its map's, its sigma too small (NEES 8-10 where the drift is large). Not (``split``
    # false) with sensors on clocks of their own: their clocks are fitted to the monitor's
    # rate, the slow part's with the rest (realism.py's clocks case failed without it); nor
    # with fewer than MIN_ARRAY sensors, whose NEES showed no excess and whose errors grew by
    # 5-10 % through their maps (benchmarks/contract_only.py, one sensor)
    slow = piecewise(g.t, *window_means(g.t, g.windows, ref, ok)[:2]) if split else None
    f = _Fluct(
        None,
        "monitor",
        float(p.noise.monitor_nT / prior.gain),
        enu=np.broadcast_to((ref if slow is None else ref - slow) / prior.gain, g.y.shape),
        transfer=Transfer(lag[0], lag[1], prior, misfit_nT=misfit),
        maps=maps,
        slow=slow,
        ref=ref,
    )
    return f, lag


def with_attitudes(pf, poses):
    """``pf`` (a ``PassFluctuation`` from the monitor, before any pose) with its monitor's
    ``Transfer`` read off each sensor's map of the monitor and its solved attitude: a map is
    the attitude times the array's fluctuation over the monitor's, so C_k^T M_k is that
    transfer, one per sensor, averaged (its sigma their scatter over the root of their
    number), the gain its inverse. None where fewer than MIN_ARRAY sensors have both."""
    ids = [s for s in pf.maps if s in poses and np.all(np.isfinite(poses[s].pose))]
    t = pf.transfer
    if t is None or len(ids) < MIN_ARRAY:
        return None
    att = _attitudes(ids, poses)
    each = att.transpose(0, 2, 1) @ np.stack([pf.maps[s] for s in ids])  # (K, 3, 3)
    a = each.mean(axis=0)
    a_sd = np.diag(each.std(axis=0, ddof=1)) / np.sqrt(len(ids))
    gain_m = np.linalg.inv(a)
    gain, gain_sd = _gain(gain_m, a_sd, t.prior)
    return dataclasses.replace(
        pf, transfer=dataclasses.replace(t, gain=gain, gain_sigma=gain_sd, matrix=gain_m)
    )


def through(pf, transfer):
    """``pf`` (from the monitor, before any pose: its geographic fluctuation the monitor's
    record over the prior gain) with the monitor's record through ``transfer`` (read off the
    maps, ``with_attitudes``: its 3 x 3 ``matrix``, monitor over array) in place of the prior
    gain; its backgrounds, fitted through each sensor's own map, are the same."""
    t, prior = pf.transfer, pf.transfer.prior
    a = np.linalg.inv(transfer.matrix)  # array over monitor
    turn = prior.gain * a.T
    return dataclasses.replace(
        pf,
        # the monitor's noise through it (rms over the axes, as ``_transfer``'s floor)
        noise_nT=pf.noise_nT * prior.gain * float(np.sqrt(np.mean(np.diag(a @ a.T)))),
        enu=_each_turned(pf.enu, turn),
        transfer=dataclasses.replace(transfer, lag_s=t.lag_s, lag_sigma_s=t.lag_sigma_s),
    )


def _each_turned(enu, turn):
    """{id: e @ turn} for the arrays ``enu`` (id -> (T, 3)), those that are views of the same
    memory (the monitor's one record on one time base, ``_from_monitor``) turned once."""
    done, out = {}, {}
    for s, e in enu.items():
        key = memory_key(e)
        if key not in done:
            done[key] = e @ turn
        out[s] = done[key]
    return out


def _gain(gain_m, a_sd, prior):
    """The gain per axis (the diagonal of ``gain_m``, monitor over array) and its 1-sigma:
    that of the transfer's diagonal ``a_sd`` (array over monitor) turned into the gain's, and
    the prior's weight added."""
    gain = np.diag(gain_m)
    gain_sd = a_sd * gain**2
    if prior.gain_sigma > 0:
        w1, w0 = 1.0 / np.maximum(gain_sd, 1e-300) ** 2, 1.0 / prior.gain_sigma**2
        gain_sd = 1.0 / np.sqrt(w1 + w0)
    return gain, gain_sd


def _coil_off(g, u, sigma, ok):
    """The sensors' coil-off epochs the monitor saw, weighted (K, T), and their readings'
    departures from their window means (K, T, 3): free of any drift and of the coil."""
    base = (g.offs & ok[None, :]) / sigma[:, None] ** 2
    fast = u - window_value(g.windows, g.offs, u)
    return base, np.nan_to_num(fast)


def _from_array(g, u, sigma):
    base = g.offs.astype(float)
    fit = alternate(u, base, sigma.copy())
    on = (g.state == 1)[None, :] & g.have & np.isfinite(fit.loo_var)
    noise = float(np.sqrt(np.mean(fit.loo_var[on]))) if on.any() else 0.0
    return _Fluct(fit.loo, "array", noise, note=_unmonitored(fit.unmonitored))


class _Model:
    """What the poses say of the pass ``g``: each sensor's attitude ``att`` (K, 3, 3), its
    modelled coil field ``coil`` (K, T, 3, zero where unknown), its norm, and where it is
    known (K, T)."""

    def __init__(self, p, g, poses):
        self.att = _attitudes(g.ids, poses)
        coil = _coil_model(p, g, poses)
        self.known = np.isfinite(coil[..., 0]) & g.have & (g.state >= 0)
        self.coil = np.nan_to_num(coil)
        self.coil_norm = np.linalg.norm(self.coil, axis=2)


def _with_poses(p, g, u, *, sigma, model, lag):
    """The fluctuation in geographic axes from every sensor's reading less its modelled coil
    field (``model``, a ``_Model``), turned by its attitude, each sensor left out of its own;
    the monitor, through the transfer fitted to the array, one more observation of it."""
    att = model.att
    v = (u - model.coil) @ att  # C_k^T u_k: ENU (matmul: einsum is 10x slower)
    w0 = model.known / (sigma[:, None] ** 2 + (COIL_MODEL_REL * model.coil_norm) ** 2)
    w = w0
    for _ in range(2 if len(g.ids) >= 3 else 0):  # Huber's: each departure from the others
        d, var = _mean_leave_one_out(v, w)
        e = v - d
        z = np.sqrt(np.einsum("kti,kti->kt", e, e) / 3 / (sigma[:, None] ** 2 + var))
        w = w0 * np.minimum(1.0, HUBER / np.maximum(z, 1e-12))
    d_all = np.einsum("kt,kti->ti", w, v) / np.maximum(w.sum(axis=0), 1e-300)[:, None]
    k_n = len(g.ids)
    transfer, mon, w_m = None, None, None
    if p.monitor is not None:
        ok = _monitor_ok(p, g, lag[0])
        transfer, mon, w_m = _transfer(p, g, ok, d_all, w=w, full=k_n >= 3, lag=lag)
        lag = (transfer.lag_s, transfer.lag_sigma_s)
    d, var = _mean_leave_one_out(v, w, mon, w_m)
    source = "array" if mon is None else "monitor"
    if mon is not None and k_n >= MIN_ARRAY:
        on = g.state == 1
        array = w.sum(axis=0)
        share = np.mean(array[on] / (array[on] + w_m[on])) if on.any() else 0.0
        source = "monitor+array" if share > 0.1 else "monitor"
    on = (g.state == 1)[None, :] & g.have & np.isfinite(var)
    noise = float(np.sqrt(np.mean(var[on]))) if on.any() else 0.0
    lost = int(np.sum(~np.isfinite(var) & (g.state == 1)[None, :] & g.have))
    d[~np.isfinite(d)] = 0.0
    local = d @ att.transpose(0, 2, 1)
    fl = _Fluct(local, source, noise, enu=d, transfer=transfer, note=_unmonitored(lost))
    return fl, lag


def _unmonitored(n):
    if not n:
        return ""
    return (
        f"{n} coil-on sample(s) where no other sensor nor a monitor saw the fluctuation: it "
        "is not removed there"
    )


def _monitor_ok(p, g, lag=0.0):
    """(T,) the epochs of known coil state whose monitor record, ``lag`` s earlier, is there:
    inside the record and none of its gaps (beyond its ends interpolation would hold its first
    or last value: a monitor 3 s early, taken so over a pass's first window, read a gain 2.5 %
    high off the maps)."""
    return ~in_gap(g.t - lag, p.monitor.time_s)[0] & (g.state >= 0)


def _mean_leave_one_out(v, w, mon=None, w_m=None):
    """Per sensor k and epoch: the weighted mean (K, T, 3) of the others' ``v`` (K, T, 3,
    geographic) and of ``mon`` (T, 3) weighted ``w_m`` (T,), and its variance per axis (K, T)
    (inf where nothing else saw it)."""
    total = w.sum(axis=0)
    r = np.einsum("kt,kti->ti", w, v)
    if mon is not None:
        total = total + w_m
        r = r + w_m[:, None] * mon
    rest = total[None, :] - w
    good = rest > 1e-12 * np.maximum(total.max(), 1e-300)
    inv = np.divide(1.0, rest, out=np.zeros_like(rest), where=good)
    d = w[..., None] * v  # in place from here: (K, T, 3) temporaries cost more than the sums
    np.subtract(r[None], d, out=d)
    d *= inv[..., None]
    var = np.where(good, inv, np.inf)
    return d, var


def _transfer(p, g, ok, d_all, *, w, full, lag):
    """The monitor's ``Transfer`` fitted to the array's fluctuation ``d_all`` (T, 3, from every
    sensor, weights ``w`` (K, T)) at the monitor's ``lag`` (s, and its sigma): array =
    A monitor(t - lag) by weighted least squares (A full 3 x 3 where ``full``, else diagonal),
    the gain (monitor over array) its inverse; the monitor's record through it, and its
    weights (T,): one over its noise and what it records that the array does not see."""
    prior = p.monitor_prior
    wa = w.sum(axis=0) * ok  # the array's information per epoch and axis
    sub = subsample(g.t.size)

    def fit(lag):
        m = monitor_ref(p, g, ok, lag)
        ws = wa[sub]
        for _ in range(3):  # Huber's weights on the regression's residuals
            a = regress(d_all[sub], m[sub], ws, full=full, prior=prior)
            e = np.sqrt(np.sum((d_all[sub] - m[sub] @ a.T) ** 2, axis=1) / 3)
            z = e * np.sqrt(wa[sub])
            scale = max(np.median(z[wa[sub] > 0]) / 0.87 if (wa[sub] > 0).any() else 1.0, 1.0)
            ws = wa[sub] * np.minimum(1.0, HUBER * scale / np.maximum(z, 1e-12)) ** 2
        chi2 = np.sum(ws * e**2 * 3) * g.t.size / sub.size
        return chi2 + ((lag - prior.lag_s) / prior.lag_sigma_s) ** 2, a, m

    lag, lag_sigma = lag
    _, a, m = fit(lag)
    mon = m @ a.T  # the array's fluctuation as the monitor gives it
    e = d_all - mon
    use = ok & (wa > 0)
    resid = np.sum(e[use] ** 2, axis=1) / 3
    misfit2 = excess_variance(resid, 1.0 / wa[use])
    gain_m = np.linalg.inv(a)
    floor = (p.noise.monitor_nT**2) * np.mean(np.diag(a @ a.T))
    w_m = ok / (floor + misfit2)
    # the gain's sigma: the regression's, from the array's weights and the misfit
    info = np.einsum(
        "t,ti,tj->ij", 1.0 / (1.0 / np.maximum(wa[use], 1e-300) + misfit2), m[use], m[use]
    )
    a_sd = np.sqrt(np.clip(np.diag(np.linalg.inv(info + 1e-12 * np.eye(3))), 0, None))
    gain, gain_sd = _gain(gain_m, a_sd, prior)
    t = Transfer(
        lag,
        lag_sigma,
        prior,
        gain,
        gain_sd,
        gain_m if full else None,
        float(np.sqrt(misfit2)) if len(g.ids) >= MIN_ARRAY else np.nan,
    )
    return t, mon, w_m


def _coil_model(p, g, poses):
    """(K, T, 3) the modelled coil field at every sensor of ``g`` (NaN where no pose is
    known; zero where the coil is off)."""
    on = g.state == 1
    out = np.zeros((len(g.ids), g.t.size, 3))
    if not on.any():
        return out
    cp = as_components(interpolate_nav(p.nav, g.t[on]))
    at = p.coil.turns * np.interp(g.t[on], p.nav.time_s, p.nav.current_A)
    zero = np.zeros(on.sum())
    for k, s in enumerate(g.ids):
        r = poses.get(s)
        if r is None or not np.all(np.isfinite(r.pose)):
            out[k, on] = np.nan
            continue
        cal = np.asarray(r.calibration, float)
        b = measurement(
            list(np.asarray(r.pose, float)),
            cp,
            p.coil,
            at,
            field_world=[zero, zero, zero],
            scale=tuple(cal[:3]),
            nonorth=tuple(cal[3:]),
        )
        out[k, on] = np.stack(np.broadcast_arrays(*b), axis=-1)
    return out


def _attitudes(ids, poses):
    """(K, 3, 3) each sensor's C_g^s from ``poses`` (identity where unknown)."""
    out = np.tile(np.eye(3), (len(ids), 1, 1))
    for k, s in enumerate(ids):
        r = poses.get(s)
        if r is not None and np.all(np.isfinite(r.pose)):
            out[k] = world2body(*np.asarray(r.pose, float)[3:6])
    return out
