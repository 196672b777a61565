"""A sensor's background as a function of time, from its coil-off windows.

The background (the main field in the sensor's axes plus its offset) drifts, random-walks and,
with a tilt creep of 0.01 deg in soft sediment, turns 50,000 nT into a 9 nT change over a pass:
it is not one constant. Here it is a level that random-walks about a straight line, seen through
the means of the coil-off windows (before and after every line) with their noise; the walk's
intensity q (nT^2/s, one for the three axes) is chosen by restricted maximum likelihood (q = 0:
the straight line; large: every window followed), the smoothed window values are joined by
straight lines (the conditional mean of such a walk between its knots), constant beyond the
first and last. What it cannot know, the walk's departure between two windows (a Brownian
bridge: sqrt(q gap / 4) at mid-line), is reported as ``Drift.bridge_nT`` and carried into the
prior of the block's background error.
"""

import functools
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from .prepare import MIN_BACKGROUND_SAMPLES

CHI2_3_MEDIAN = 2.365974
# the chance that the array's backgrounds, each a straight line, pass for walking (pooled; a
# sensor's own walk, and a constant's rate, at this chance over the array's sensors)
FALSE_ALARM = 0.01
WALK_MATERIAL = 0.5  # a walk whose mid-line bridge is under this share of a window's noise is none


@dataclass
class Drift:
    """One sensor's background in one pass: its ``rate_nT_per_h`` (3,) per sensor axis (the
    straight line about which it walks), its largest departure from a constant (nT, norm), the
    number of coil-off windows, its expected departure from the windows' line at mid-line
    (``bridge_nT``, per axis: sqrt(q gap / 4) of the random walk; NaN with no gap), whether the
    windows follow it (that departure under the sensor's noise), and the noise of a window's
    mean (``knot_nT``, per axis)."""

    rate_nT_per_h: np.ndarray
    max_departure_nT: float
    windows: int
    bridge_nT: float
    followable: bool
    knot_nT: float = 0.0


def backgrounds(g, r, sigma, constant=None):
    """Each sensor's background from its readings less the fluctuation ``r`` (K, T, 3) on the
    pass ``g`` (``arraycal.passgrid.Grid``; its coil-off epochs are all that is read, so ``g``
    may be the pass at its windows' epochs alone, ``passgrid.at_windows``): the means of its
    coil-off windows smoothed as a level that random-walks about a straight line (the walk's
    intensity by restricted maximum likelihood, over the array's sensors together, or the
    sensor's own where larger, each only where significant and its bridge material: none, the
    line; a wild one, every window followed), joined by straight lines. Returns each sensor's
    ``Drift``, its noise, and the knots (times (W,), values (W, 3)) its background is the
    piecewise-linear function through (``piecewise``; one knot, a constant: for a sensor with
    no window of enough epochs ``constant(k)`` (3,), by default the mean of ``r`` where it
    has data, zero without)."""
    drifts, noise, knots, curves = [], sigma.copy(), [], []
    for k in range(r.shape[0]):
        tm, vm, n = _window_sums(g.t, g.windows, r[k], g.offs[k])
        e = r[k][g.offs[k]] - vm[g.windows[g.offs[k]]]  # the coil-off epochs are in windows
        if e.shape[0] > 10:
            noise[k] = max(np.sqrt(np.median(np.sum(e**2, axis=1)) / CHI2_3_MEDIAN), 1e-3)
        good = n >= MIN_BACKGROUND_SAMPLES
        knots.append((tm[good], vm[good], n[good]))
    # the walk's intensity of the array, pooled (the sensors share their make and their
    # seabed); a sensor whose own is larger keeps its own
    ll = [likelihoods(tk, vk, noise[k] ** 2 / nk) for k, (tk, vk, nk) in enumerate(knots)]
    usable = [x for x in ll if np.all(np.isfinite(x))]
    each = FALSE_ALARM / max(len(usable), 1)
    own = [_walk(x, each) for x in ll]
    pooled = _walk(np.sum(usable, axis=0), FALSE_ALARM) if usable else 0.0
    for k, (tk, vk, nk) in enumerate(knots):
        if tk.size == 0:
            if constant is not None:
                const = constant(k)
            else:
                const = r[k][g.have[k]].mean(axis=0) if g.have[k].any() else np.zeros(3)
            curves.append((g.t[:1], const[None, :]))
            drifts.append(Drift(np.zeros(3), 0.0, 0, np.nan, False))
            continue
        gaps = np.diff(tk)
        knot = float(noise[k] / np.sqrt(np.median(nk)))
        q = max(own[k], pooled) if tk.size >= 3 else 0.0
        if not _bridge(q, gaps) > WALK_MATERIAL * knot:
            q = 0.0  # significant over many sensors, but lost in a window's noise
        level, rate, q = smooth(tk, vk, noise[k] ** 2 / nk, q, false_alarm=each)
        curves.append((tk, level))
        bridge = _bridge(q, gaps)
        departure = float(np.max(np.linalg.norm(level - level.mean(axis=0), axis=1)))
        followed = bool(not bridge > noise[k])
        drifts.append(Drift(rate, departure, int(tk.size), bridge, followed, knot))
    return drifts, noise, curves


def _bridge(q, gaps):
    """A walk of intensity ``q`` (nT^2/s): its expected departure from the straight line at
    mid-line, sqrt(q gap / 4) with the median of ``gaps`` (s); NaN without a gap."""
    return float(np.sqrt(q * np.median(gaps) / 4)) if gaps.size else np.nan


def _walk(ll, false_alarm):
    """The intensity of largest likelihood ``ll`` (over Q_GRID) where the walk is significant
    against none (the straight line), else 0: the likelihood ratio beyond the point that a
    line's noise passes with probability ``false_alarm`` (the ratio of a variance at the
    boundary, 0 at q = 0, is half chi-square(0), half chi-square(1))."""
    if not np.all(np.isfinite(ll)):
        return 0.0
    best = int(np.argmax(ll))
    threshold = NormalDist().inv_cdf(1.0 - false_alarm) ** 2
    return float(Q_GRID[best]) if 2.0 * (ll[best] - ll[0]) > threshold else 0.0


def window_value(labels, keep, v):
    """(T, 3) each epoch's window mean of ``v`` over the ``keep`` epochs (NaN outside); with
    ``keep`` (K, T) and ``v`` (K, T, 3), each row's own (K, T, 3), at once."""
    keep, n_l = np.asarray(keep), int(labels.max()) + 1
    rows = 1 if keep.ndim == 1 else keep.shape[0]
    inside = labels >= 0
    sel = keep & inside
    # one bin per row and window
    idx = (labels if keep.ndim == 1 else np.arange(rows)[:, None] * n_l + labels[None, :])[sel]
    n = np.bincount(idx, minlength=rows * n_l)
    means = np.stack(
        [np.bincount(idx, v[..., i][sel], n.size) / np.maximum(n, 1) for i in range(3)], axis=1
    )
    out = np.full(v.shape, np.nan)
    if keep.ndim == 1:
        out[inside] = means[labels[inside]]
    else:
        out[:, inside] = means.reshape(rows, n_l, 3)[:, labels[inside]]
    return out


Q_GRID = np.r_[0.0, np.logspace(-8, 0, 17)]  # random-walk intensities tried, nT^2/s


def smooth(t, v, var, q=None, *, false_alarm=FALSE_ALARM):
    """Smoothed knot values (W, 3) of knots ``v`` (W, 3) at times ``t`` (W,) with noise
    variances ``var`` (W,): level = a + b t + a random walk of intensity q (nT^2/s, the same
    on the three axes; where not given, by restricted maximum likelihood over Q_GRID); the
    rate b (3,) nT/h and q."""
    if q is None:
        q = Q_GRID[int(np.argmax(likelihoods(t, v, var)))]
    if q == 0 and (t.size < 3 or not _rate_significant(t, v, var, false_alarm)):
        # a constant, the paper's mean: with two windows a rate would rest on the noise the
        # windows' scatter cannot check (the paper's passes: spurious rates of 5 nT/h)
        return _fit(t, v, var, 0.0, slope=False)[1:] + (q,)
    return _fit(t, v, var, q)[1:] + (q,)


def _rate_significant(t, v, var, false_alarm):
    """Whether the knots' straight line has a rate the noise does not explain: its chi-square
    over the three axes beyond the point chi-square(3) passes with ``false_alarm`` (11.34 at
    1 %)."""
    h = np.column_stack([np.ones(t.size), (t - t[0]) / 3600.0])
    a = h.T @ (h / var[:, None])
    beta = np.linalg.solve(a, h.T @ (v / var[:, None]))
    var_rate = np.linalg.inv(a)[1, 1]
    return float(np.sum(beta[1] ** 2) / var_rate) > _chi2_3_point(false_alarm)


@functools.lru_cache(maxsize=8)
def _chi2_3_point(p):
    """The point chi-square(3) exceeds with probability ``p``: its survival function,
    2 (1 - Phi(sqrt x)) + sqrt(2 x / pi) exp(-x / 2), inverted by bisection."""
    lo, hi = 0.0, 200.0
    for _ in range(60):
        x = 0.5 * (lo + hi)
        tail = 2 * (1 - NormalDist().cdf(np.sqrt(x))) + np.sqrt(2 * x / np.pi) * np.exp(-x / 2)
        lo, hi = (x, hi) if tail > p else (lo, x)
    return 0.5 * (lo + hi)


def likelihoods(t, v, var):
    """(len(Q_GRID),) the restricted log-likelihood of each intensity (zero but the first with
    fewer than three knots: no walk is told from a line by two); all intensities at once, as
    ``_fit``'s."""
    if t.size < 3:
        return np.r_[0.0, np.full(Q_GRID.size - 1, -np.inf)]
    tau = t - t[0]
    h = np.column_stack([np.ones(t.size), tau / 3600.0])
    c = Q_GRID[:, None, None] * np.minimum(tau[:, None], tau[None, :]) + np.diag(var)
    ci = np.linalg.inv(c)  # (Q, W, W)
    cih = ci @ h
    a = h.T @ cih  # (Q, 2, 2)
    beta = np.linalg.solve(a, cih.swapaxes(1, 2) @ v)  # (Q, 2, 3)
    res = v - h @ beta
    quad = np.einsum("qwi,qwx,qxi->q", res, ci, res)
    return -0.5 * (quad + 3 * np.linalg.slogdet(c)[1] + 3 * np.linalg.slogdet(a)[1])


def _fit(t, v, var, q, *, slope=True):
    w = t.size
    tau = t - t[0]
    h = np.column_stack([np.ones(w), tau / 3600.0])[:, : min(w, 2 if slope else 1)]
    kmin = np.minimum(tau[:, None], tau[None, :])
    c = q * kmin + np.diag(var)
    ci = np.linalg.inv(c)
    a = h.T @ ci @ h
    beta = np.linalg.solve(a, h.T @ ci @ v)
    res = v - h @ beta
    ll = -0.5 * (
        np.einsum("wi,wx,xi->", res, ci, res)
        + 3 * np.linalg.slogdet(c)[1]
        + 3 * np.linalg.slogdet(a)[1]
    )
    level = h @ beta + q * kmin @ ci @ res
    rate = beta[1] if beta.shape[0] > 1 else np.zeros(3)
    return ll, level, rate


def window_labels(off):
    """(T,) the coil-off window of each epoch (0, 1, ... in time order; -1 outside one):
    runs of ``off`` (T,) epochs of at least MIN_BACKGROUND_SAMPLES."""
    labels = np.full(off.size, -1)
    edges = np.flatnonzero(np.diff(np.r_[0, off.astype(int), 0]))
    n = 0
    for a, b in zip(edges[::2], edges[1::2]):
        if b - a >= MIN_BACKGROUND_SAMPLES:
            labels[a:b] = n
            n += 1
    return labels


def window_means(t, labels, v, keep):
    """Per window with at least MIN_BACKGROUND_SAMPLES ``keep`` epochs: its mean time (W,),
    the mean of ``v`` (W, 3) and the number of epochs (W,)."""
    tm, vm, n = _window_sums(t, labels, v, keep)
    good = n >= MIN_BACKGROUND_SAMPLES
    return tm[good], vm[good], n[good]


def _window_sums(t, labels, v, keep):
    """``window_means`` of every window, however few its ``keep`` epochs (means 0 with none)."""
    sel = keep & (labels >= 0)
    lab = labels[sel]
    n = np.bincount(lab, minlength=labels.max() + 1) if lab.size else np.zeros(0, int)
    den = np.where(n > 0, n, 1)
    tm = np.bincount(lab, t[sel], n.size) / den
    vm = np.stack([np.bincount(lab, v[sel, i], n.size) / den for i in range(3)], axis=1)
    return tm, vm, n


def piecewise(t, knot_t, knot_v):
    """(T, 3) the piecewise-linear function through the knots, constant beyond the ends (zero
    without knots)."""
    if knot_t.size == 0:
        return np.zeros((t.size, 3))
    return np.stack([np.interp(t, knot_t, knot_v[:, i]) for i in range(3)], axis=1)


def first_noise(u, use, adjacent=True):
    """(K,) a first guess of each sensor's noise (nT): its epoch-to-epoch differences where
    ``use`` (K, T), of the epochs that follow one another (``adjacent`` (T - 1,), by default
    every one: ``u`` may be a pass's windows' epochs alone)."""
    d = np.diff(u, axis=1)
    both = use[:, 1:] & use[:, :-1] & adjacent
    out = np.ones(u.shape[0])
    for k in range(u.shape[0]):
        dk = d[k][both[k]]
        if dk.size:
            out[k] = np.sqrt(np.median(np.sum(dk**2, axis=1)) / (2 * CHI2_3_MEDIAN))
    return np.maximum(out, 1e-3)
