"""The array as its own monitor before any pose is known: the fluctuation from the sensors'
coil-off epochs alone.

Every sensor reads the same fluctuation d(t), each through its own 3 x 3 map M_k (its attitude
and axis errors, unknown yet): u_k(t) = M_k d(t) + noise. Alternating least squares over the
coil-off epochs fits the maps (d in the axes of the sensor with most epochs: any other choice
gives the same M_k d); then at every epoch, the coil-on ones too, the fluctuation in each
sensor's axes is the weighted least-squares estimate from the others, Huber-weighted (a sensor
under the coil departs from the rest). Once poses are known, ``arraycal.fluctuation`` does
better: it takes each sensor's modelled coil field off and turns the rest by its attitude.
"""

from dataclasses import dataclass

import numpy as np

from .backgrounds import CHI2_3_MEDIAN

HUBER = 2.5  # whitened residual beyond which an epoch of a sensor is weighted down
FIT_EPOCHS = 4000  # epochs (at most, evenly spread) the maps are fitted on
ROUNDS = 6  # alternations of the fluctuation and the maps


def subsample(n):
    """Indices of at most FIT_EPOCHS of n epochs, evenly spread."""
    return np.arange(0, n, max(1, int(np.ceil(n / FIT_EPOCHS))))


@dataclass
class _Fit:
    maps: np.ndarray  # (K, 3, 3)
    loo: np.ndarray  # (K, T, 3) the fluctuation in each sensor's axes, itself left out
    loo_var: np.ndarray  # (K, T) its variance per axis, nT^2
    unmonitored: int


def alternate(u, base, sigma):
    """No monitor, no pose: fit ``u`` (K, T, 3) = M_k d(t) + noise over the coil-off epochs
    (``base`` (K, T) 1 where an epoch of a sensor counts) by alternating least squares (d in
    the axes of the sensor with most epochs); every epoch's fluctuation in each sensor's axes
    from the others (Huber-weighted: a sensor under the coil departs from the rest)."""
    k_n, t_n = u.shape[:2]
    sub = subsample(t_n)
    us, bs = u[:, sub], base[:, sub]
    ref = int(np.argmax(base.sum(axis=1)))
    others = (np.arange(k_n) != ref)[:, None]
    maps = _fit_maps(us, bs * others, np.broadcast_to(us[ref], us.shape))
    maps[ref] = np.eye(3)
    for _ in range(ROUNDS):
        d, _ = _leave_one_out(us, bs / sigma[:, None] ** 2, maps)
        maps = _fit_maps(us, bs, d)
        e2 = np.sum((us - d @ maps.transpose(0, 2, 1)) ** 2, axis=2)
        for k in range(k_n):
            if (bs[k] > 0).sum() > 10:
                sigma[k] = max(np.sqrt(np.median(e2[k, bs[k] > 0]) / CHI2_3_MEDIAN), 1e-3)
    # every epoch (the coil-on ones too), Huber-weighted against the others
    w = np.ones((k_n, t_n)) / sigma[:, None] ** 2
    for _ in range(3):
        d, var = _leave_one_out(u, w, maps)
        z = np.sqrt(np.sum((u - d @ maps.transpose(0, 2, 1)) ** 2, axis=2) / 3)
        z /= np.sqrt(sigma[:, None] ** 2 + var)
        w = np.minimum(1.0, HUBER / np.maximum(z, 1e-12)) ** 2 / sigma[:, None] ** 2
    loo = d @ maps.transpose(0, 2, 1)
    unmonitored = int(np.sum(~np.isfinite(var)))
    loo[~np.isfinite(loo)] = 0.0
    return _Fit(maps, loo, var, unmonitored)


def _fit_maps(u, w, d):
    """(K, 3, 3) least-squares maps M_k with u_k(t) = M_k d_k(t), weights ``w`` (K, T)."""
    wd = w[:, :, None] * d
    a = d.swapaxes(1, 2) @ wd
    b = u.swapaxes(1, 2) @ wd
    ridge = (1e-9 * np.trace(a, axis1=1, axis2=2) + 1e-300)[:, None, None] * np.eye(3)
    return np.linalg.solve(a + ridge, b.swapaxes(1, 2)).swapaxes(1, 2)


def _leave_one_out(u, w, maps):
    """Per sensor k and epoch: the fluctuation (K, T, 3) by weighted least squares from every
    other sensor, and the variance per axis (K, T) of M_k times it (inf where nothing else
    saw it)."""
    mtm = np.einsum("kji,kjl->kil", maps, maps)
    n = (w.T @ mtm.reshape(-1, 9)).reshape(-1, 3, 3)
    r = np.einsum("kt,kti->ti", w, u @ maps)
    d = np.empty_like(u)
    var = np.empty(u.shape[:2])
    scale = np.trace(n, axis1=1, axis2=2) / 3
    for k in range(u.shape[0]):
        nk = n - w[k][:, None, None] * mtm[k]
        rk = r - w[k][:, None] * (u[k] @ maps[k])
        good = np.trace(nk, axis1=1, axis2=2) / 3 > 1e-6 * np.maximum(scale, 1e-300)
        nk[~good] = np.eye(3)
        inv = np.linalg.inv(nk)
        d[k] = (inv @ rk[:, :, None])[:, :, 0]
        d[k][~good] = 0.0
        var[k] = np.trace(maps[k] @ inv @ maps[k].T, axis1=1, axis2=2) / 3
        var[k][~good] = np.inf
    return d, var
