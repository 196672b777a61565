"""Per-sample weights of the full method: sensor (and monitor) noise plus the navigation noise
propagated through the model (a sample under the coil, where the gradient is steep, counts for
less), the sensor noise, and with it the navigation noise, estimated from the residuals where
pass.toml does not give them, and Huber weights (no weight for an isolated wild sample)."""

import numpy as np

from .nlp import whitening
from .noise import ASSUMED_SENSOR_NT

WINDOW = 2  # consecutive samples summed for the variance components
# a reading whose whitened residual norm exceeds WILD and WILD_MEDIANS times its sensor's
# median, while its neighbours' do not, is a gross error (a lost digit, a spike: a chi(3)
# variable passes 10 with probability ~1e-21) and gets no weight, if its sensor has at most
# WILD_SHARE of its samples (at least one) like it; runs of them, or more, are a misfit of the
# model, left to Huber's weights and to the goodness of fit (``arraycal.gates``)
WILD = 10.0
WILD_MEDIANS = 10.0
WILD_SHARE = 0.01


def identity(samples, sigma):
    """Whitening matrices (N, 9) of sensor noise alone, ``sigma`` per sensor."""
    s = np.asarray(sigma, float)[_sensor_of(samples)]
    return np.eye(3).ravel()[None, :] / s[:, None]


def initial_noise(problem, k, opt):
    """Sensor k's reading noise (nT) to weight with before the residuals tell."""
    if opt.method == "paper":
        return 1.0  # the paper's unit weights: residuals in nT
    given = problem.sensor_reading_sigma(k)
    return max(given, 0.01) if given is not None else ASSUMED_SENSOR_NT


def reweight(problem, samples, x, sensor_sigma, *, opt, robust, reject=None):
    """Per-sample whitening: sensor noise plus navigation noise through the model; Huber weights.

    Noise that pass.toml does not give is estimated from the residuals at x: each sensor's noise
    (``robust_noise``), and where the navigation noise is not given either, with it, per pass,
    factors on its position and attitude parts (``variance_components``). Returns the whitening
    matrices (N, 9), the sensor noise per sensor, the number of down-weighted samples per
    sensor, the navigation noise factors (passes, 2) (1 where given), and per sample (N,) the
    factor that takes Huber's weight off the whitening (the isolated wild samples still left
    out where ``reject``), for the goodness of fit.
    """
    sensor = _sensor_of(samples)
    pass_of = np.array([b.pass_index for b in samples.blocks])[samples.block]
    n_pass = int(pass_of.max()) + 1
    pass_variance = np.zeros((n_pass, 6))
    if opt.nav_weighting:
        pass_variance = np.array([n.nav_variance() for n in problem.pass_noise])
    known = np.array([n.nav_given for n in problem.pass_noise], bool).reshape(-1, 2)
    known |= not opt.nav_weighting
    estimated = [problem.sensor_reading_sigma(k) is None for k in range(len(sensor_sigma))]
    sigma, factor = list(sensor_sigma), np.ones((n_pass, 2))

    blocks = samples.blocks

    def noise():  # the kernel's residuals, traces, whitening and whitened norms at x
        v = np.empty((len(blocks), 7))  # per block
        v[:, :6] = (pass_variance * np.repeat(factor, 3, axis=1))[[b.pass_index for b in blocks]]
        v[:, 6] = np.square(np.asarray(sigma, float))[[b.sensor for b in blocks]]
        return samples.noise(x, v)

    raw, traces, w0, e = noise()  # the traces at factors 1
    if any(estimated) or not known.all():
        r2 = (raw**2).sum(axis=1)
        v = traces.sum(axis=1) / 3
        rows = rows_by_sensor(sensor, samples.block)
        for k in np.flatnonzero(estimated):
            mine = rows.get(int(k), np.zeros(0, int))
            sigma[k] = robust_noise(r2[mine], v[mine])
        if not known.all():
            win = _windows(samples)
            u = raw[win].sum(axis=1) / np.sqrt(WINDOW)  # (W, 3)
            sigma, factor = variance_components(
                (u**2).sum(axis=1),
                sensor[win[:, 0]],
                pass_of[win[:, 0]],
                traces[win].mean(axis=1),
                sigma=sigma,
                estimated=estimated,
                known=known,
            )
        del raw, traces, w0, e  # not beside their remake (400 sensors: 100 MB)
        raw, _, w0, e = noise()
    kept = np.ones_like(e)
    if robust if reject is None else reject:
        kept[isolated_wild(e, sensor, samples.block, len(sigma))] = 0.0
    omega = np.minimum(kept, opt.huber_threshold / np.maximum(e, 1e-300)) if robust else kept
    down = np.bincount(sensor, omega < 1, len(sigma)).astype(int)
    weights = w0
    weights *= np.sqrt(omega)[:, None]  # in place: not a second (N, 9) beside it
    # weights * unhuber[:, None] are the whitening without Huber's weights (kept is 0 or 1)
    unhuber = np.where(omega > 0, kept / np.sqrt(np.where(omega > 0, omega, 1.0)), 0.0)
    return weights, sigma, down, factor, unhuber


def isolated_wild(e, sensor, block, n_sensors):
    """(N,) true for the samples whose whitened residual norm ``e`` exceeds WILD and
    WILD_MEDIANS times their sensor's median while the samples before and after them in their
    block (``block`` (N,), samples in time order) do not, where their sensor (``sensor`` (N,))
    has at most WILD_SHARE of its samples (at least one) like them: one
    wild sample, left with Huber's weight, would add about ``huber_threshold * e`` to its
    sensor's chi-square and inflate every sigma by its square root."""
    median = np.zeros(n_sensors)
    for k, mine in rows_by_sensor(sensor, block).items():
        median[k] = np.median(e[mine])
    wild = (e > WILD) & (e > WILD_MEDIANS * median[sensor])
    same = np.diff(block) == 0
    wild &= ~np.r_[False, wild[:-1] & same] & ~np.r_[wild[1:] & same, False]
    count = np.bincount(sensor, wild, n_sensors)
    allowed = np.maximum(1.0, WILD_SHARE * np.bincount(sensor, None, n_sensors))
    return wild & (count <= allowed)[sensor]


def rows_by_sensor(sensor, block):
    """{sensor: its samples' rows (array)}, from the runs of ``block`` (N,) (each block's rows
    in a run, ``Samples``' order) and each sample's ``sensor`` (N,): not one (N,) mask a
    sensor."""
    firsts = np.flatnonzero(np.r_[True, np.diff(block) != 0])
    runs = {}
    for a, b in zip(firsts, np.r_[firsts[1:], block.size]):
        runs.setdefault(int(sensor[a]), []).append(np.arange(a, b))
    return {k: np.concatenate(r) for k, r in runs.items()}


def reading_whitening(nav_cov, sensor_sigma):
    """Whitening matrices (N, 9) of readings whose noise is the navigation noise propagated
    through the model, ``nav_cov`` (N, 3, 3) nT^2, plus the sensor (and monitor) noise,
    isotropic, of 1-sigma ``sensor_sigma`` (N,) or one for all, nT: the one per-sample
    covariance of the estimator (the ``noise`` kernel's, ``Samples.noise``) and the Fisher
    prediction."""
    s2 = np.square(np.asarray(sensor_sigma, float))
    return whitening(nav_cov + s2[..., None, None] * np.eye(3))


def _windows(samples):
    """Row indices (W, WINDOW) of runs of WINDOW consecutive samples within each block."""
    out = []
    for i in range(len(samples.blocks)):
        rows = np.arange(samples.start[i], samples.stop[i])
        m = rows.size // WINDOW * WINDOW
        out.append(rows[:m].reshape(-1, WINDOW))
    return np.concatenate(out) if out else np.zeros((0, WINDOW), int)


def variance_components(r2, sensor, pass_of, traces, *, sigma, estimated, known, rounds=12):
    """Sensor noise (where ``estimated``) and navigation-noise factors (where not ``known``)
    fitted together to squared residuals: E r2_i = 3 s_k^2 + f_p A_i + f_a C_i, with ``traces``
    (N, 2) = (A, C) the traces of the position and attitude parts of the navigation covariance
    at factor 1, ``sensor`` and ``pass_of`` (N,) each residual's. ``reweight`` gives it the
    residuals summed over WINDOW consecutive samples (over sqrt(WINDOW)), whose variance counts
    the correlation of neighbouring samples as the estimate feels it: navigation noise
    interpolated between epochs is half as large sample by sample as it counts in the estimate
    (``benchmarks/README.md``: single samples gave overconfident covariances; longer windows a
    poorly determined split between sensor and navigation noise). Iteratively reweighted least
    squares (weights 1 / (E r2_i)^2: the spread of r2 grows with its mean), every component
    non-negative, residuals beyond 6 times their expectation (spikes) left out. Returns the
    sensor noise per sensor and the factors (passes, 2), 1 where known."""
    s2 = np.square(np.asarray(sigma, float))
    factor = np.ones(known.shape)
    for _ in range(rounds):
        pred = 3 * s2[sensor] + (traces * factor[pass_of]).sum(axis=1)
        keep = r2 < 6 * pred
        w = np.where(keep, 1.0 / pred**2, 0.0)
        nav = (traces * factor[pass_of]).sum(axis=1)
        num = np.bincount(sensor, w * (r2 - nav), len(s2))
        den = 3 * np.bincount(sensor, w, len(s2))
        fit = np.maximum(num / np.where(den > 0, den, 1.0), 1e-4)
        s2 = np.where(estimated, fit, s2)
        for j in range(len(known)):
            free = ~known[j]
            if free.any():
                rows = (pass_of == j) & keep
                sw = np.sqrt(w[rows])
                y = r2[rows] - 3 * s2[sensor[rows]] - traces[rows][:, ~free] @ factor[j, ~free]
                from scipy.optimize import nnls  # 0.4 s to import: only when needed

                factor[j, free] = nnls(traces[rows][:, free] * sw[:, None], y * sw)[0]
    return list(np.sqrt(s2)), factor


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
