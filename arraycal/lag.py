"""Where a monitor is: the lag at which its record fits the sensors' readings best, and the
regressions of its transfer.

Before any pose is known, the sensors' coil-off epochs (their departures from their window
means: free of drift and coil) are fitted by the monitor at a trial lag, each sensor through its
own 3 x 3 map (its attitude and axis errors over the monitor's gain): the cost is the chi-square
left. The lag is searched on every sample interval by cross-correlation (a white fluctuation,
the paper's, fits at one sample only), refined on two finer grids by the exact cost, and its
sigma read off a parabola through the last (the cost a chi-square, its prior's term added).
"""

import numpy as np

from .array_monitor import subsample
from .backgrounds import CHI2_3_MEDIAN, window_value

MAX_LAG_S = 120.0


def monitor_ref(p, g, ok, lag):
    """The monitor's record at the epochs of ``g`` as the array sees it ``lag`` s later, less
    its mean over the coil-off windows (where ``ok``), (T, 3)."""
    m = _monitor_at(p, g.t - lag)
    off = ok & (g.windows >= 0)
    return m - (m[off].mean(axis=0) if off.any() else m.mean(axis=0))


def _monitor_at(p, t):
    mt, mb = p.monitor.time_s, p.monitor.b_nT
    return np.stack([np.interp(t, mt, mb[:, i]) for i in range(3)], axis=1)


def maps_fit(u, w, m):
    """(K, 3, 3) least-squares maps with u_k(t) = M_k m(t), weights ``w`` (K, T)."""
    return _normal_maps(*_normals(_weighted(u, w), w, m))[0]


def _weighted(u, w):
    """(3K, T) the weighted data w_k(t) u_k(t) of ``_normals``, one row per sensor and axis."""
    k_n, t_n = w.shape
    return (w[:, :, None] * u).transpose(0, 2, 1).reshape(3 * k_n, t_n)


def _normals(wu, w, m):
    """The normal equations of ``_maps``: A_k = sum_t w m m^T (K, 3, 3, ``_moments``), B_k =
    sum_t w u m^T (K, 3, 3), ``wu`` from ``_weighted``, by matrix products (einsum's loops are
    many times slower here)."""
    return _moments(w, m), (wu @ m).reshape(w.shape[0], 3, 3)


def _moments(w, m):
    k_n, t_n = w.shape
    return (w @ (m[:, :, None] * m[:, None, :]).reshape(t_n, 9)).reshape(k_n, 3, 3)


def _normal_maps(a, b):
    """The maps M_k = B_k A_k^-1 and the chi-square they take off: sum_k tr(B_k A_k^-1 B_k^T)."""
    a = a + (1e-9 * np.trace(a, axis1=1, axis2=2) + 1e-300)[:, None, None] * np.eye(3)
    maps = np.linalg.solve(a, b.swapaxes(1, 2)).swapaxes(1, 2)
    return maps, float(np.sum(maps * b))


def lag_fit(p, g, ok, u, *, w, cols, prior):
    """Before any pose is known: the lag (s) of the array behind the monitor that fits the
    sensors' coil-off epochs best (their departures ``u`` (K, C, 3) from their window means,
    weights ``w`` (K, C), at the epochs ``cols`` (C,) of the pass ``g``, those of its coil-off
    windows), each sensor with its own 3 x 3 map, and its 1-sigma."""
    t, windows, ok_w = g.t[cols], g.windows[cols], ok[cols]
    sub = subsample(cols.size)
    us, ws = u[:, sub], w[:, sub]
    total = float(np.sum(ws[:, :, None] * us**2))
    wus = _weighted(us, ws)

    def at_windows(lag):  # the monitor's departures from its window means, (C, 3)
        m = _monitor_at(p, t - lag)
        return np.nan_to_num(m - window_value(windows, ok_w, m))

    def cost(lag):
        chi2 = total - _normal_maps(*_normals(wus, ws, at_windows(lag)[sub]))[1]
        return chi2 * cols.size / sub.size + ((lag - prior.lag_s) / prior.lag_sigma_s) ** 2

    a = _moments(w, at_windows(0.0))
    coarse = _coarse(p, g, ok, w[:, :, None] * u, cols=cols, a=a, prior=prior)
    return _search(cost, g, prior, coarse)


def _search(cost, g, prior, coarse=None):
    """The lag minimising ``cost`` within four prior sigmas of the prior's (at most MAX_LAG_S):
    on every sample interval by ``coarse`` (lags -> costs, fast), else a grid of ``cost``; two
    finer grids; a parabola; and its 1-sigma from the parabola's curvature (the cost a
    chi-square)."""
    if prior.lag_sigma_s <= 0:
        return prior.lag_s, 0.0
    half = min(4 * prior.lag_sigma_s, MAX_LAG_S)
    interval = float(np.median(np.diff(g.t)))
    step = interval if coarse is not None else max(interval, half / 20)
    lags = prior.lag_s + np.arange(-half, half + step / 2, step)
    costs = coarse(lags) if coarse is not None else np.array([cost(v) for v in lags])
    best = lags[int(np.argmin(costs))]
    for _ in range(2):
        step = max(step / 8, interval / 50)
        lags = best + step * np.arange(-4, 5)
        costs = np.array([cost(v) for v in lags])
        best = lags[int(np.argmin(costs))]
    c = np.polyfit(lags - best, costs, 2)
    if c[0] <= 0:
        return float(best), float(prior.lag_sigma_s)
    return float(best + np.clip(-c[1] / (2 * c[0]), -step, step)), float(1.0 / np.sqrt(c[0]))


def _coarse(p, g, ok, x, *, cols, a, prior):
    """``_search``'s coarse costs (less a constant) at lags on whole sample intervals: the
    maps' chi-square taken off, -sum_k tr(B_k(L) A_k^-1 B_k(L)^T), with B_k(L) = sum_c x_k(c)
    m(t_c - L)^T over the coil-off epochs ``cols`` (C,) of the pass ``g``, ``x`` (K, C, 3)
    the weighted data there and m the monitor at lag 0 (its departures from its window means,
    zero outside the pass), A_k (K, 3, 3) held at lag 0. B is one matrix product (3K, C) x
    (C, 3 lags), ``LAG_BLOCK`` lags at a time: the FFT cross-correlation of the whole pass it
    replaces took 3.4 s a pass at 400 sensors, most of the fluctuation stage's growth."""
    interval = float(np.median(np.diff(g.t)))
    m = monitor_ref(p, g, ok, 0.0)
    m = np.nan_to_num(m - window_value(g.windows, ok, m)) * ok[:, None]
    a = a + (1e-9 * np.trace(a, axis1=1, axis2=2) + 1e-300)[:, None, None] * np.eye(3)
    a_inv = np.linalg.inv(a)[:, None]  # (K, 1, 3, 3)
    k_n, c_n = x.shape[:2]
    xt = x.transpose(0, 2, 1).reshape(3 * k_n, c_n)

    def costs(lags):
        n = np.rint(lags / interval).astype(int)
        out = np.empty(lags.size)
        for i in range(0, n.size, LAG_BLOCK):
            at = cols[:, None] - n[None, i : i + LAG_BLOCK]  # (C, l) the monitor's epochs
            inside = (at >= 0) & (at < m.shape[0])
            mg = m[np.clip(at, 0, m.shape[0] - 1)] * inside[..., None]  # (C, l, 3)
            b = (xt @ mg.reshape(c_n, -1)).reshape(k_n, 3, -1, 3).swapaxes(1, 2)  # (K, l, 3, 3)
            out[i : i + LAG_BLOCK] = -np.sum((b @ a_inv) * b, axis=(0, 2, 3))
        return out + ((lags - prior.lag_s) / prior.lag_sigma_s) ** 2

    return costs


LAG_BLOCK = 128  # lags of ``_coarse`` a product: (C, 128, 3) of the monitor at a time


def maps_misfit(fast, base, ref_fast, maps):
    """What the monitor records that the array does not see (nT rms per axis, beyond the
    noise), from the coil-off epochs: each sensor's departures from its map of the monitor
    (``maps`` (K, 3, 3) fitted to ``fast`` (K, T, 3) weighted ``base`` (K, T)), taken back
    to the monitor's axes and averaged over the array, against their noise (as
    ``fluctuation._transfer`` does with every epoch)."""
    e = (fast - ref_fast @ maps.transpose(0, 2, 1)) @ np.linalg.inv(maps).transpose(0, 2, 1)
    total = base.sum(axis=0)
    use = total > 0
    mean = np.einsum("kt,kti->ti", base, e)[use] / total[use, None]
    return float(np.sqrt(excess_variance(np.sum(mean**2, axis=1) / 3, 1 / total[use])))


def excess_variance(resid, noise_var):
    """What residuals hold beyond their noise, per axis (nT^2), by medians: ``resid`` (n,) each
    epoch's squared residual norm over 3, ``noise_var`` (n,) its noise's variance per axis."""
    return max(float(np.median(resid)) / (CHI2_3_MEDIAN / 3) - float(np.median(noise_var)), 0.0)


def regress(d, m, w, *, full, prior):
    """A (3, 3) with d = A m, weights ``w`` (T,); the prior gain's inverse where the data are
    silent (diagonal without ``full``)."""
    a0 = np.eye(3) / prior.gain
    if prior.gain_sigma <= 0:
        return a0
    lam = 1.0 / (prior.gain_sigma / prior.gain**2) ** 2
    if full:
        mm = np.einsum("t,ti,tj->ij", w, m, m) + lam * np.eye(3)
        dm = np.einsum("t,ti,tj->ij", w, d, m) + lam * a0
        return np.linalg.solve(mm.T, dm.T).T
    num = np.einsum("t,ti,ti->i", w, d, m) + lam / prior.gain
    den = np.einsum("t,ti->i", w, m * m) + lam
    return np.diag(num / den)
