"""Posterior covariance of the joint estimate: undamped J^T W J plus priors, shared parameters
marginalised by a Schur complement, per-sensor marginals, and rank and conditioning checks.

Each block's background error (``arraycal.nlp``) touches that block alone: it is marginalised
first, block by block. The information matrix then has arrow structure: a 12 x 12 block per
sensor (A_k), its coupling to the shared parameters (B_k) and the shared block (C). With
S = C - sum_k B_k^T A_k^-1 B_k,

    cov(shared)   = S^-1
    cov(sensor k) = A_k^-1 + A_k^-1 B_k S^-1 B_k^T A_k^-1

which is exact (not an approximation) and never forms the full matrix.
"""

from dataclasses import dataclass, field

import numpy as np

from .nlp import N_SENSOR, kept


@dataclass
class Posterior:
    sensor_cov: list  # (12, 12) per sensor, NaN rows/columns for fixed unknowns or unobservable
    shared_cov: np.ndarray  # (S, S) over the shared unknowns, NaN for fixed ones
    min_information: np.ndarray  # (K,) smallest eigenvalue of each normalised sensor block
    chi2: np.ndarray  # (K,) whitened residual sum of squares per sensor
    n_residuals: np.ndarray  # (K,)
    # sensor k on an own clock: its (12, 12) covariance were its clock's unknowns known
    given_clock: dict = field(default_factory=dict)
    # the arrow's pieces (``arraycal.navcorr``): per sensor A_k^-1 (12, 12) (NaN where fixed
    # or unobservable) and A_k^-1 B_k (12, S) (zeros there), each sensor's variance factor (K,)
    own_cov: list = field(default_factory=list)
    gain: list = field(default_factory=list)
    variance_factor: np.ndarray = None


def posterior(problem, normals, variance_factor, *, min_information, pose_prior_info=None):
    """Covariances from the blocks' information.

    ``problem`` (``arraycal.problem.Problem``) gives the blocks, the unknowns, the priors
    (sigma inf where there is none) and the free unknowns; ``normals[i]`` is block i's
    Gauss-Newton normal matrix J^T J (20, 20) of its whitened residuals and their sum of
    squares; ``variance_factor(chi2, dof)`` gives the factor by
    which a sensor's data variance is scaled; ``pose_prior_info`` (optional, K x (6, 6)) is prior
    information on each sensor's pose (the inverse of an earlier solve's covariance, zeros where
    there is none), added to the diagonal priors.
    """
    blocks, unknowns = problem.blocks, problem.unknowns
    prior_sigma, free = problem.sigma, problem.free
    k_n = len(unknowns.sensor_ids)
    shared = unknowns.shared()
    n_s = shared.size
    a = np.zeros((k_n, N_SENSOR, N_SENSOR))
    b = np.zeros((k_n, N_SENSOR, n_s))
    c_blocks = np.zeros((k_n, n_s, n_s))
    chi2, nres = np.zeros(k_n), np.zeros(k_n, int)
    has_prior = np.isfinite(prior_sigma) & (prior_sigma > 0)
    prior_info = np.zeros(prior_sigma.size)
    prior_info[has_prior] = 1.0 / np.square(prior_sigma[has_prior])
    for blk, (normal, sq) in zip(blocks, normals):
        nk = kept(len(blk.z_index))
        normal = _offset_marginalised(normal, blk.z_index[nk:], prior_info, free)
        gi = blk.z_index[N_SENSOR:nk] - unknowns.moment
        k = blk.sensor
        a[k] += normal[:N_SENSOR, :N_SENSOR]
        b[k][:, gi] += normal[:N_SENSOR, N_SENSOR:]
        c_blocks[k][np.ix_(gi, gi)] += normal[N_SENSOR:, N_SENSOR:]
        chi2[k] += sq
        nres[k] += 3 * len(blk.obs)
    fs = free[shared]
    c = np.diag(prior_info[shared])
    sensor_cov, min_info, factors = [], np.zeros(k_n), np.ones(k_n)
    inv_a, keep = [], []
    for k in range(k_n):
        idx = unknowns.sensor(k)
        f = free[idx]
        dof = max(nres[k] - int(f.sum()), 1)
        s2 = factors[k] = variance_factor(chi2[k], dof)
        a[k] /= s2
        b[k] /= s2
        ak = a[k] + np.diag(prior_info[idx])
        if pose_prior_info is not None:
            ak[:6, :6] += pose_prior_info[k]
        sub = ak[np.ix_(f, f)]
        d = np.sqrt(np.diag(sub))
        if np.any(d == 0) or not np.all(np.isfinite(sub)):
            min_info[k] = 0.0
        else:
            min_info[k] = np.linalg.eigvalsh(sub / np.outer(d, d))[0]
        observable = min_info[k] >= min_information
        keep.append(observable)
        inv = np.full((N_SENSOR, N_SENSOR), np.nan)
        if observable:
            inv[np.ix_(f, f)] = np.linalg.inv(sub)
            c += c_blocks[k] / s2
        inv_a.append(inv)
    shared_cov = np.full((n_s, n_s), np.nan)
    if fs.any():
        schur = c[np.ix_(fs, fs)].copy()
        for k in range(k_n):
            if keep[k]:
                f = free[unknowns.sensor(k)]
                bk = b[k][np.ix_(f, fs)]
                schur -= bk.T @ inv_a[k][np.ix_(f, f)] @ bk
        shared_cov[np.ix_(fs, fs)] = np.linalg.inv(schur)
    clock_of = {}  # sensor -> positions in ``shared`` of its own clocks' free unknowns
    for blk in blocks:
        if blk.clock is not None:
            mine = unknowns.clock(blk.clock) - unknowns.moment
            clock_of.setdefault(blk.sensor, set()).update(int(i) for i in mine if fs[i])
    at = np.cumsum(fs) - 1  # position among the free shared unknowns
    given_clock, gains = {}, np.zeros((k_n, N_SENSOR, n_s))
    for k in range(k_n):
        cov = inv_a[k].copy()
        if keep[k] and fs.any():
            f = free[unknowns.sensor(k)]
            g = inv_a[k][np.ix_(f, f)] @ b[k][np.ix_(f, fs)]
            gains[k][np.ix_(f, fs)] = g
            s_ff = shared_cov[np.ix_(fs, fs)]
            cov[np.ix_(f, f)] += g @ s_ff @ g.T
            if clock_of.get(k):
                # conditioned on the clock: cov - C_kc C_cc^-1 C_ck, C_kc = -g S^-1 (its columns)
                cc = at[sorted(clock_of[k])]
                cross = g @ s_ff[:, cc]
                given = cov.copy()
                given[np.ix_(f, f)] -= cross @ np.linalg.solve(s_ff[np.ix_(cc, cc)], cross.T)
                given_clock[k] = given
        sensor_cov.append(cov)
    return Posterior(
        sensor_cov, shared_cov, min_info, chi2, nres, given_clock, inv_a, list(gains), factors
    )


def _offset_marginalised(normal, offset_index, prior_info, free):
    """A block's normal matrix (20, 20) reduced to (17, 17) (21 to 18 with a drift) by
    marginalising its background error (with its prior) by a Schur complement; the error is
    dropped where it is held fixed."""
    nk = kept(len(normal))
    f = free[offset_index]
    if not f.any():
        return normal[:nk, :nk]
    oo = normal[nk:, nk:][np.ix_(f, f)] + np.diag(prior_info[offset_index][f])
    ko = normal[:nk, nk:][:, f]
    return normal[:nk, :nk] - ko @ np.linalg.solve(oo, ko.T)


def trend_pulls(problem, samples, whitening):
    """``line_trend_consider``'s pulls, gathered block by block from the whitened Jacobians as
    ``Samples.linearised_normals`` gives them (its ``each``, returned first): per block with a
    line background (``obs.background_trend_nT``), the gradient (width, 3) a unit linear trend
    over the line, (t - mid) / half-length per axis, puts on its unknowns; ``whitening`` (N,
    9) that of ``samples`` (``arraycal.nlp.Samples``)."""
    pulls = {}
    w = whitening.reshape(-1, 3, 3)

    def each(i, r, jac):
        b = problem.blocks[i]
        if not b.obs.background_trend_nT > 0 or len(b.obs) < 2:
            return
        t = b.obs.time_s
        shape = (t - 0.5 * (t[0] + t[-1])) / max(0.5 * (t[-1] - t[0]), 1e-9)
        pulls[i] = np.einsum("nkz,nkl,n->zl", jac, w[samples.rows(i)], shape)

    return each, pulls


def line_trend_consider(problem, pulls, *, normals, sensor_cov):
    """(K, 12, 12) what each line's background adds to each sensor's covariance beyond its
    own error (estimated: the line block's background error): a walking background departs
    from the straight line between two windows as a Brownian bridge, which a constant leaves
    a trend of, taken as a linear trend over the line, (t - mid) / half-length times the
    1-sigma ``obs.background_trend_nT`` per axis (mean square q gap / 12: the bridge's about
    its mean), a consider parameter. Its pull on the gradient of the sensor's 12 unknowns
    (``pulls``, by block, from ``trend_pulls``), once the line's background error has taken
    its part (the block's normal matrix ``normals`` (B, 20, 20) with the priors), turns into
    a pose change through the sensor's covariance ``sensor_cov`` (K, 12, 12)."""
    out = np.zeros((len(problem.by_sensor), 12, 12))
    prior = np.where(np.isfinite(problem.sigma), 1.0 / np.square(problem.sigma), 0.0)
    for i, g in pulls.items():
        b = problem.blocks[i]
        hb = normals[i] + np.diag(prior[b.z_index])
        own = np.arange(b.z_index.size - 3, b.z_index.size)  # its background error
        if problem.free[b.z_index[own]].all():
            g = g - hb[:, own] @ np.linalg.solve(hb[np.ix_(own, own)], g[own])
        cov = np.nan_to_num(sensor_cov[b.sensor])
        dq = cov @ g[:12]
        out[b.sensor] += b.obs.background_trend_nT**2 * dq @ dq.T
    return out
