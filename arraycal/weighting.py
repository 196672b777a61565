"""Per-sample weights of the full method: sensor noise plus the navigation noise propagated
through the model (a sample under the coil, where the gradient is steep, counts for less), the
sensor noise estimated robustly where pass.toml does not give it, and Huber weights."""

import numpy as np

from .nlp import block_raw_residual, navigation_covariance, whitening


def identity(block, sigma):
    return np.tile((np.eye(3) / sigma).ravel(), (len(block.obs), 1))


def initial_noise(blocks_of_sensor, opt):
    if opt.method == "paper":
        return 1.0  # the paper's unit weights: residuals in nT
    given = blocks_of_sensor[0].obs.noise.sensor_nT
    return max(given, 0.01) if given is not None else 0.5


def reweight(blocks, x, sensor_sigma, opt, robust):
    """Per-sample whitening: sensor noise plus navigation noise through the model; Huber weights.

    Returns the whitening matrices (n, 9) per block, the sensor noise per sensor (estimated
    robustly where pass.toml does not give it) and the number of down-weighted samples per sensor.
    """
    k_n = len(sensor_sigma)
    raw, nav_cov = [], []
    for b in blocks:
        z = x[b.z_index]
        n = len(b.obs)
        raw.append(block_raw_residual(b, z))
        nav_cov.append(navigation_covariance(b, z) if opt.nav_weighting else np.zeros((n, 3, 3)))
    sigma = list(sensor_sigma)
    for k in range(k_n):
        mine = [i for i, b in enumerate(blocks) if b.sensor == k]
        if blocks[mine[0]].obs.noise.sensor_nT is None:
            r2 = np.concatenate([(raw[i] ** 2).sum(axis=1) for i in mine])
            v = np.concatenate([np.trace(nav_cov[i], axis1=1, axis2=2) / 3 for i in mine])
            sigma[k] = robust_noise(r2, v)
    weights, down = [], np.zeros(k_n, int)
    for i, b in enumerate(blocks):
        w0 = whitening(nav_cov[i] + sigma[b.sensor] ** 2 * np.eye(3)).reshape(-1, 3, 3)
        e = np.linalg.norm(np.einsum("nij,nj->ni", w0, raw[i]), axis=1)
        omega = (
            np.minimum(1.0, opt.huber_threshold / np.maximum(e, 1e-300))
            if robust
            else np.ones_like(e)
        )
        down[b.sensor] += int((omega < 1).sum())
        weights.append((np.sqrt(omega)[:, None, None] * w0).reshape(-1, 9))
    return weights, sigma, down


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
