"""Navigation noise is one draw per epoch, the same for every sensor: its share of the covariance.

The estimator weights each reading by its own covariance (``arraycal.weighting``): sensor noise
plus the navigation noise propagated through the model. That treats the navigation noise as
independent from sensor to sensor, but at one epoch the coil's recorded pose, and its error, is
the same for every sensor that sees the coil. Each sensor's own pose hardly cares (its data are
its own), but the unknowns every sensor shares (the passes' attitude biases and clock offsets,
the coil moment) are averaged over the sensors as if their navigation errors were independent:
their sigmas came out too small (``benchmarks/bias_honesty.py``: the biases' errors about 1.6
times their sigmas, 1.0 with the navigation noise switched off), and through them every
sensor's.

The estimate is left as it is (weighting by the full covariance across sensors would couple
every sensor at an epoch); its covariance is the sandwich of a least-squares estimate whose
weights ignore a correlation. With the whitened Jacobians J_i of sample i over its block's
unknowns (the background error marginalised as ``arraycal.covariance`` does) and its whitened
sensitivity N_i to the navigation pose (the same Jacobian's columns: the coil field depends on
sensor less coil position, and the attitude biases enter as recorded less bias), a sample's
gradient moves by u_i = J_i^T N_i nu_t for the navigation error nu_t (variance V, the one the
weights use) of its epoch t. The weights count sum_i u_i V u_i^T; the truth is sum_t U_t V U_t^T,
U_t = sum_{i at t} u_i. The difference E adds C E C to the posterior covariance C (the
information's inverse, its arrow structure kept). Samples are at one epoch when they have the
same time in the same pass: every sensor on the navigation's clock samples at the same stamps.
The navigation noise between consecutive stamps is interpolated; as for a single sensor's
weights, the correlation of neighbours is counted by the full variance per sample
(``arraycal.weighting.variance_components``).
"""

import numpy as np

from .nlp import N_SENSOR, kept

# the block unknowns whose Jacobian columns are, less their sign, the reading's sensitivity to
# the recorded coil pose (x, y, z; heading, pitch, roll): the sensor's position and the biases
NAV_COLUMNS = np.array([0, 1, 2, N_SENSOR + 1, N_SENSOR + 2, N_SENSOR + 3])


def with_epochs(post, problem, samples, *, x, weights, nav_factor, normals, opt):
    """``post`` with ``epoch_covariance`` at ``x`` (whitening ``weights``) added to its sensors'
    and shared covariances (in place; ``opt`` the solve's settings, for ``min_information``)."""
    epoch, shared = epoch_covariance(
        problem,
        samples,
        x=x,
        weights=weights,
        nav_factor=nav_factor,
        normals=normals,
        post=post,
        min_information=opt.min_information,
    )
    post.sensor_cov = [c + e for c, e in zip(post.sensor_cov, epoch)]
    post.shared_cov = post.shared_cov + shared
    return post


def epoch_covariance(problem, samples, *, x, weights, nav_factor, normals, post, min_information):
    """What the navigation noise shared by every sensor at one epoch adds to the posterior
    ``post`` (``arraycal.covariance.posterior``): (K, 12, 12) per sensor and (S, S) over the
    shared unknowns. The whitened Jacobians come from ``Samples.each_linearised`` at ``x``
    with the whitening matrices ``weights`` (N, 9) the posterior used, a chunk of blocks at a
    time, twice (the epochs' sums, then each sample's share): never all at once.
    ``nav_factor`` (passes, 2) the factors on each pass's navigation noise (position,
    attitude) those weights used, ``normals`` (B, width, width) each block's J^T J; sensors
    whose information is below ``min_information`` (unobservable) take no part.

    With L = [g_1; ...; g_K; -I] (g_k = A_k^-1 B_k, ``post.gain``), P the shared covariance
    and D_k = A_k^-1 (``post.own_cov``) the covariance is blockdiag(D_k) + L P L^T, so C E C
    needs E L alone: sum_i u_i (V_t - v_i), v_i = u_i^T L and V_t the sum of v over epoch t
    (E's own blocks of the sensors are zero: a sensor's stamps increase, one sample an
    epoch)."""
    unk = problem.unknowns
    k_n, n_s = len(unk.sensor_ids), unk.shared().size
    sd = np.sqrt(
        np.array([p.nav_variance() for p in problem.pass_noise])
        * np.repeat(np.asarray(nav_factor, float), 3, axis=1)
    )  # (passes, 6)
    keep = np.asarray(post.min_information) >= min_information
    p = np.nan_to_num(post.shared_cov)
    gain = np.asarray(post.gain).reshape(k_n, N_SENSOR, n_s)
    out = np.zeros((k_n, N_SENSOR, N_SENSOR))
    # only readings that share their epoch with another count (none on an own clock, alone)
    blocks = [i for i, b in enumerate(samples.blocks) if keep[b.sensor]]
    keys = [_epoch_key(samples.blocks[i]) for i in blocks]
    every, count = np.unique(np.concatenate(keys or [[]]).astype(np.int64), return_counts=True)
    paired = [count[np.searchsorted(every, k)] > 1 for k in keys]
    todo = [(i, m, k[m]) for i, m, k in zip(blocks, paired, keys) if m.any()]
    if not todo:
        return out, np.zeros((n_s, n_s))
    # the shared unknowns they reach: L's columns with a nonzero in their rows
    cols = set()
    for i, _, _ in todo:
        b = samples.blocks[i]
        cols |= set(np.flatnonzero(np.any(gain[b.sensor] != 0, axis=0)))
        cols |= set(b.z_index[N_SENSOR : kept(b.z_index.size)] - unk.moment)
    cols = np.array(sorted(cols))
    parts = {
        i: _Part(problem, samples, i, rows=m, cols=cols, sd=sd, normals=normals, post=post)
        for i, m, _ in todo
    }
    epoch = {i: np.searchsorted(every, k) for i, _, k in todo}
    total = np.zeros((every.size, 6, cols.size))  # V_t

    def sums(i, r, j):
        if i in parts:
            total[epoch[i]] += parts[i].of(j)[2]  # one sample an epoch in a block

    samples.each_linearised(x, weights, sums)
    el = np.zeros((N_SENSOR * k_n + n_s, n_s))  # E L (zero beyond the columns ``cols``)

    def shares(i, r, j):
        q = parts.get(i)
        if q is None:
            return
        flat, nav, v = q.of(j)
        y = (nav @ (total[epoch[i]] - v)).reshape(-1, cols.size)  # the others of its epochs
        z = q.reduce.T @ (flat.T @ y)  # (kept, C)
        el[N_SENSOR * q.sensor : N_SENSOR * (q.sensor + 1), cols] += z[:N_SENSOR]
        el[np.ix_(N_SENSOR * k_n + q.pos, cols)] += z[N_SENSOR:]

    samples.each_linearised(x, weights, shares)
    lel = gain.reshape(-1, n_s).T @ el[: N_SENSOR * k_n] - el[N_SENSOR * k_n :]
    shared = p @ lel @ p
    for k in range(k_n):
        d, g = np.nan_to_num(post.own_cov[k]), gain[k]
        cross = d @ el[N_SENSOR * k : N_SENSOR * (k + 1)] @ p @ g.T
        out[k] = cross + cross.T + g @ shared @ g.T
    return out, shared


class _Part:
    """One block for ``epoch_covariance``: its sensor, its samples that share their epoch with
    another (``rows``, a mask), the positions among the shared unknowns of its shared ones,
    ``reduce`` (width, kept) that takes the background error out (u_i = reduce^T J_i^T N_i)
    and ``local`` L's rows of its unknowns in the columns that matter; ``of(j)`` its paired
    samples' whitened Jacobians (m 3, width) from the block's (n, 3, width), their navigation
    sensitivity in units of its sigma (m, 3, 6) and v_i = u_i^T L (m, 6, C)."""

    def __init__(self, problem, samples, i, *, rows, cols, sd, normals, post):
        blk = samples.blocks[i]
        width = samples.width
        nk = kept(width)
        self.sensor, self.rows, self.all = blk.sensor, rows, bool(rows.all())
        # the sign dropped; the variance factor scales the sample's gradient as its weights do
        self.scale = sd[blk.pass_index] / np.sqrt(post.variance_factor[blk.sensor])
        self.reduce = np.eye(width)[:, :nk]
        off = blk.z_index[nk:]
        free = problem.free[off]
        if free.any():  # the background error marginalised, as ``covariance.posterior`` does
            sig = problem.sigma[off]
            prior = np.where(np.isfinite(sig), 1.0 / np.square(sig), 0)
            h = normals[i]
            oo = h[nk:, nk:][np.ix_(free, free)] + np.diag(prior[free])
            self.reduce[nk + np.flatnonzero(free)] = -np.linalg.solve(oo, h[nk:, :nk][free])
        self.pos = blk.z_index[N_SENSOR:nk] - problem.unknowns.moment
        local = np.zeros((nk, cols.size))
        local[:N_SENSOR] = np.asarray(post.gain[blk.sensor])[:, cols]
        local[N_SENSOR + np.arange(self.pos.size), np.searchsorted(cols, self.pos)] = -1.0
        self.to_l = self.reduce @ local  # (width, C)

    def of(self, j):
        j = j if self.all else j[self.rows]
        nav = j[:, :, NAV_COLUMNS] * self.scale
        flat = j.reshape(-1, j.shape[2])
        q = (flat @ self.to_l).reshape(len(j), 3, -1)  # (m, 3, C)
        return flat, nav, np.swapaxes(nav, 1, 2) @ q


def _epoch_key(blk):
    """(m,) each of a block's samples' pass and time (to the microsecond) as one integer."""
    t = np.round(np.asarray(blk.obs.time_s, float) * 1e6).astype(np.int64)
    return t * 4096 + blk.pass_index
