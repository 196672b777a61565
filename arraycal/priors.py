"""Priors and bounds of the joint estimate's unknowns (``arraycal.nlp``), from the equipment's
figures (``arraycal.noise``) and the layout; shared by the solver and the Fisher prediction."""

import numpy as np

from .covariance import N_KEPT


def prior_model(unk, by_sensor, blocks, opt, layout):
    """Prior means (zero for every error) and 1-sigma (inf where there is no prior)."""
    mu, sig = np.zeros(unk.n), np.full(unk.n, np.inf)
    for b in blocks:
        sig[b.z_index[N_KEPT:]] = background_sigma(b.obs, opt)
    for k, bs in enumerate(by_sensor):
        idx = unk.sensor(k)
        sig[idx[6:]] = calibration_sigma(bs[0].obs.noise)
        sid = unk.sensor_ids[k]
        if opt.layout_prior and layout is not None and sid in layout.ids:
            row = layout.index()[sid]
            sh, sz = layout.sigma_hz_m[row]
            if np.isfinite(sh) and np.isfinite(sz):
                mu[idx[:3]] = layout.pose[row, :3]
                sig[idx[:3]] = [sh, sh, sz]
    noise = blocks[0].obs.noise
    sig[unk.moment] = noise.moment_rel
    for j, name in enumerate(unk.pass_names):
        sig[unk.passes(j)] = pass_sigma(
            next(b.obs.noise for b in blocks if b.obs.pass_name == name)
        )
    return mu, sig


def background_sigma(obs, opt):
    """Prior 1-sigma (nT) of a block's background error: the reading noise over sqrt(n_off)."""
    noise = obs.noise_nT if obs.noise_nT is not None else 0.5
    return noise / np.sqrt(max(obs.n_off, 1))


def calibration_sigma(noise):
    """Prior 1-sigma (6,) of a sensor's scale errors (relative) and non-orthogonality (rad)."""
    return np.array([noise.sensor_scale_rel] * 3 + [np.radians(noise.sensor_orthogonality_deg)] * 3)


def pass_sigma(noise):
    """Prior 1-sigma (4,) of a pass's heading, pitch, roll biases (rad) and clock offset (s)."""
    h, a = np.radians(noise.nav_heading_bias_deg), np.radians(noise.nav_attitude_bias_deg)
    return np.array([h, a, a, noise.time_offset_s])


def free_unknowns(unk, opt, sig):
    free = np.ones(unk.n, bool)
    free[unk.offsets :] = opt.background_offset
    for k in range(len(unk.sensor_ids)):
        free[unk.sensor(k)[6:]] = opt.self_calibration
    free[unk.moment] = opt.moment_scale
    for j in range(len(unk.pass_names)):
        idx = unk.passes(j)
        free[idx[:3]] = opt.nav_bias
        free[idx[3]] = opt.time_offset
    return free & (sig > 0)


def bounds(unk, by_sensor):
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
    return lo, hi
