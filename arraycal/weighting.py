"""Per-sample weights of the full method: sensor (and monitor) noise plus the navigation noise
propagated through the model (a sample under the coil, where the gradient is steep, counts for
less), the sensor noise estimated robustly where pass.toml does not give it, and Huber
weights."""

import numpy as np

from .nlp import navigation_covariance, whitening


def identity(samples, sigma):
    """Whitening matrices (N, 9) of sensor noise alone, ``sigma`` per sensor."""
    s = np.asarray(sigma, float)[_sensor_of(samples)]
    return np.eye(3).ravel()[None, :] / s[:, None]


def initial_noise(blocks_of_sensor, opt):
    if opt.method == "paper":
        return 1.0  # the paper's unit weights: residuals in nT
    given = blocks_of_sensor[0].obs.noise_nT
    return max(given, 0.01) if given is not None else 0.5


def reweight(samples, x, sensor_sigma, opt, robust):
    """Per-sample whitening: sensor noise plus navigation noise through the model; Huber weights.

    Returns the whitening matrices (N, 9), the sensor noise per sensor (estimated robustly where
    pass.toml does not give it) and the number of down-weighted samples per sensor.
    """
    blocks = samples.blocks
    sensor = _sensor_of(samples)
    if opt.nav_weighting:
        raw, jn = samples.navigation(x)
        variance = np.array([b.obs.noise.nav_variance() for b in blocks])[samples.block]
        nav_cov = navigation_covariance(jn, variance)
    else:
        raw, nav_cov = samples.raw_residual(x), np.zeros((samples.n, 3, 3))
    sigma = list(sensor_sigma)
    for k in range(len(sigma)):
        mine = sensor == k
        if next(b for b in blocks if b.sensor == k).obs.noise_nT is None:
            r2 = (raw[mine] ** 2).sum(axis=1)
            v = np.trace(nav_cov[mine], axis1=1, axis2=2) / 3
            sigma[k] = robust_noise(r2, v)
    s2 = np.square(sigma)[sensor]
    w0 = whitening(nav_cov + s2[:, None, None] * np.eye(3)).reshape(-1, 3, 3)
    e = np.linalg.norm(np.einsum("nij,nj->ni", w0, raw), axis=1)
    omega = (
        np.minimum(1.0, opt.huber_threshold / np.maximum(e, 1e-300)) if robust else np.ones_like(e)
    )
    down = np.bincount(sensor, omega < 1, len(sigma)).astype(int)
    return (np.sqrt(omega)[:, None, None] * w0).reshape(-1, 9), sigma, down


def _sensor_of(samples):
    """(N,) the sensor of each sample."""
    return np.array([b.sensor for b in samples.blocks])[samples.block]


def robust_noise(r2, v, floor=0.01):
    """Sensor noise s such that median(|r|^2 / (s^2 + v)) is the chi-square(3) median."""
    target = 2.365974  # median of chi-square with 3 degrees of freedom
    lo, hi = np.log(floor), np.log(max(np.sqrt(np.median(r2)), floor) * 10)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if np.median(r2 / (np.exp(2 * mid) + v)) > target:
            lo = mid
        else:
            hi = mid
    return float(np.exp(hi))
