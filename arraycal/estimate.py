"""The joint estimator: one casadi NLP over every sensor of the array, from one or more passes.

Method ``full`` (the default) estimates, with every sensor's pose: its per-axis scale and
non-orthogonality (self-calibration), the coil moment scale, each pass's navigation attitude
biases and clock offset (shared by all sensors), each with a prior from the equipment's figures
(``arraycal.noise``). Samples are weighted by their own covariance, sensor and monitor noise
plus navigation noise propagated through the model (a sample close under the coil, where the
gradient is steep, is noisier), with a Huber loss on the whitened residuals; both by
iteratively reweighted Gauss-Newton on one NLP.

Method ``paper`` is eqs. 9-10 of the paper: pose only, unit weights, no priors.

The uncertainty is the posterior covariance (``arraycal.covariance``): the undamped J^T W J at
the solution plus the priors, shared parameters marginalised, scaled up by the residual variance
where the fit is worse than the noise model says. A sensor whose information matrix is singular,
or nearly so, is ``unobservable`` with no sigma.
"""

import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from .covariance import posterior
from .errors import InputError
from .joint import JointNLP
from .kernels import blas_single_threaded
from .nlp import N_SENSOR, PASS_NAMES, Samples, Unknowns, make_blocks
from .priors import bounds, free_unknowns, prior_model
from .search import search_minima
from .weighting import identity, initial_noise, reweight

_GOOD_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
METHODS = ("full", "paper")


@dataclass(frozen=True)
class SolveSettings:
    """Settings of ``solve``. Targets are on 1-sigma: 3-D position sigma and largest angle sigma."""

    method: str = "full"
    # 'search' (grid + Wahba over the whole survey), 'layout' (the search near each layout
    # position), 'paper' (fixed start below); None: 'layout' where a layout is given, else 'search'
    start: str | None = None
    paper_start: tuple = (0.0, 0.0, -31.0, 0.0, 0.0, 0.0)  # m, deg
    self_calibration: bool = True
    moment_scale: bool = True
    nav_bias: bool = True
    time_offset: bool = True
    nav_weighting: bool = True
    background_offset: bool = True  # estimate each block's background error (nlp docstring)
    robust: bool = True
    huber_threshold: float = 3.5  # on the norm of a sample's whitened 3-vector
    layout_prior: bool = True
    window_depths: float = 2.0  # samples farther than this many depths are left out (0: none)
    irls_iterations: int = 8
    ambiguity_chi2: float = 9.0  # another minimum this close in chi-square makes a sensor weak
    target_position_m: float = 0.05
    target_attitude_deg: float = 0.2
    max_iter: int = 500
    tol: float = 1e-7
    verbose: bool = False
    min_information: float = 1e-10
    unobservable_position_m: float = 10.0
    unobservable_attitude_deg: float = 30.0

    def effective(self):
        """The settings with the extras the method does not use switched off."""
        if self.method == "paper":
            return replace(
                self,
                self_calibration=False,
                moment_scale=False,
                nav_bias=False,
                time_offset=False,
                nav_weighting=False,
                background_offset=False,
                robust=False,
                layout_prior=False,
            )
        return self


@dataclass
class Fit:
    """The samples a sensor was fitted to in one pass: ``time_s`` (n,), the measured reading
    less its background and the model's, ``measured_nT`` and ``modelled_nT`` (n, 3), sensor
    axes."""

    pass_name: str
    time_s: np.ndarray
    measured_nT: np.ndarray
    modelled_nT: np.ndarray


@dataclass
class SensorResult:
    """Estimate for one sensor: pose (6,) m/rad, covariance (6, 6) m/rad (NaN if unobservable),
    self-calibration (6,) = scale (3, relative) and non-orthogonality (3, rad) with its sigma."""

    sensor_id: str
    pose: np.ndarray
    cov: np.ndarray
    rms_nT: float
    samples: int
    status: str
    note: str = ""
    passes: list = field(default_factory=list)
    calibration: np.ndarray = field(default_factory=lambda: np.zeros(6))
    calibration_sigma: np.ndarray = field(default_factory=lambda: np.full(6, np.nan))
    noise_nT: float = np.nan
    downweighted: int = 0
    chi2_per_dof: float = np.nan
    alternatives: list = field(default_factory=list)  # [(pose (6,), delta chi-square)]
    fits: list = field(default_factory=list)  # Fit per pass

    @property
    def sigma(self):
        """1-sigma (6,) in m and rad."""
        return np.sqrt(np.diag(self.cov))

    @property
    def sigma_position_m(self):
        """3-D position sigma: square root of the trace of the position covariance."""
        return float(np.sqrt(np.trace(self.cov[:3, :3])))


@dataclass
class Solution:
    sensors: list
    return_status: str
    iterations: int
    settings: SolveSettings
    shared: dict = field(default_factory=dict)
    irls_iterations: int = 0
    navigation_noise: dict = field(default_factory=dict)  # per pass: 1-sigma the weights used

    def by_id(self):
        return {s.sensor_id: s for s in self.sensors}

    @property
    def converged(self):
        return self.return_status in _GOOD_STATUS


def solve(observations, settings=None, layout=None, progress=None):
    """Estimate every sensor's pose jointly from ``observations`` (see ``arraycal.prepare``).

    ``layout`` (optional ``Layout``) gives starting positions (and attitudes where known) when
    ``settings.start`` is 'layout' (or None: the default, 'layout' where a layout is given), a
    prior with its sigmas (method ``full``), and lists sensors that have no data (reported
    unobservable). ``progress(done, total)`` hears of each iteratively reweighted round.
    Returns a ``Solution``; check ``Solution.converged`` and each
    sensor's ``status``.
    """
    with blas_single_threaded():
        return _solve(observations, settings, layout, progress)


def _solve(observations, settings, layout, progress):
    settings = settings or SolveSettings()
    if settings.start is None:
        settings = replace(settings, start="search" if layout is None else "layout")
    if settings.method not in METHODS:
        raise InputError(f"unknown method {settings.method!r} (available: {', '.join(METHODS)})")
    opt = settings.effective()
    ids = list(dict.fromkeys(o.sensor_id for o in observations))
    if not ids:
        return Solution(_no_data(layout, ids), "No_Data", 0, settings)
    searched = {
        sid: _start([o for o in observations if o.sensor_id == sid], sid, opt, layout)
        for sid in ids
    }
    starts = {sid: found[0][0] for sid, found in searched.items()}
    observations = _window(observations, starts, opt)
    unk = Unknowns(ids, dict.fromkeys(o.pass_name for o in observations), len(observations))
    blocks = make_blocks(observations, unk)
    by_sensor = [[b for b in blocks if b.sensor == k] for k in range(len(ids))]

    x0 = np.zeros(unk.n)
    for k, sid in enumerate(ids):
        x0[unk.sensor(k)[:6]] = starts[sid]
    mu, sig = prior_model(unk, by_sensor, blocks, opt, layout)
    lbx, ubx = bounds(unk, by_sensor)
    free = free_unknowns(unk, opt, sig)
    lbx = np.where(free, lbx, mu)
    ubx = np.where(free, ubx, mu)
    x0 = np.clip(np.where(free, x0, mu), lbx, ubx)
    samples = Samples(blocks)
    nlp = JointNLP(samples, unk, np.where(free, mu, 0.0), np.where(free, sig, np.inf), opt)

    sensor_sigma = [initial_noise(bs, opt) for bs in by_sensor]
    weights = identity(samples, sensor_sigma)
    if opt.nav_weighting:
        weights, _, _, nav_factor = reweight(samples, x0, sensor_sigma, opt, robust=False)
    status, iterations, irls = "unknown", 0, 0
    nav_factor = np.ones((len(unk.pass_names), 2))
    x = x0
    down = np.zeros(len(ids), int)
    for irls in range(1, opt.irls_iterations + 1):  # noqa: B007  (irls is reported)
        x, status, its = nlp.solve(x, lbx, ubx, weights)
        iterations += its
        if progress:
            progress(irls, None)
        if opt.method == "paper" or status not in _GOOD_STATUS:
            break
        new, sensor_sigma, down, nav_factor = reweight(samples, x, sensor_sigma, opt, opt.robust)
        change = max(
            np.abs(a - b).max() / (np.abs(b).max() + 1e-30)
            for a, b in zip(samples.split(new), samples.split(weights))
        )
        weights = new
        if change < 1e-2:
            break

    if opt.method == "paper":

        def factor(chi2, dof):
            return chi2 / dof
    else:

        def factor(chi2, dof):
            return max(1.0, chi2 / dof)

    h, _, sq = samples.normals(*samples.linearised(x, weights))
    post = posterior(blocks, list(zip(h, sq)), unk, sig, free, factor, opt.min_information)
    raws = samples.split(samples.raw_residual(x))
    converged = status in _GOOD_STATUS
    results = [
        _sensor_result(
            sid,
            k,
            x,
            unk,
            by_sensor[k],
            post,
            opt,
            converged,
            sensor_sigma[k],
            down[k],
            searched[sid][1:],
            [raws[i] for i, b in enumerate(blocks) if b.sensor == k],
        )
        for k, sid in enumerate(ids)
    ]
    results += _no_data(layout, ids)
    shared = _shared_report(unk, x, post, sig, free)
    nav = _navigation_noise(unk, blocks, nav_factor) if opt.nav_weighting else {}
    return Solution(results, status, iterations, settings, shared, irls, nav)


def _window(observations, starts, opt):
    """Keep each sensor's samples within ``window_depths`` depths (and at least 40 m)
    horizontally of its starting position: farther, the coil field is under 10 % of its peak and
    its information (which falls as r^-8) is negligible, while it costs as much to evaluate."""
    if not opt.window_depths:
        return observations
    out = []
    for o in observations:
        p = starts[o.sensor_id]
        radius = window_radius_m(float(np.mean(o.coil_pose[:, 2]) - p[2]), opt)
        keep = np.hypot(o.coil_pose[:, 0] - p[0], o.coil_pose[:, 1] - p[1]) <= radius
        if keep.sum() >= 10:
            out.append(o.subset(keep))
    kept = {o.sensor_id for o in out}
    # a sensor whose start lies away from every sample keeps its data: the NLP decides
    return out + [o for o in observations if o.sensor_id not in kept]


def window_radius_m(depth_m, opt):
    """Horizontal reach (m) of the samples a sensor ``depth_m`` below the coil is fitted to."""
    return max(40.0, opt.window_depths * depth_m) if opt.window_depths else np.inf


def _start(obs_list, sid, settings, layout):
    """Distinct starting poses, best first, with their delta chi-square: [(pose, dchi2), ...]."""
    if settings.start == "paper":
        p = np.array(settings.paper_start, float)
        return [(np.concatenate([p[:3], np.radians(p[3:])]), 0.0)]
    near = None
    if settings.start == "layout" and layout is not None and sid in layout.ids:
        row = layout.index()[sid]
        sh, sz = layout.sigma_hz_m[row]
        near = (
            *layout.pose[row, :3],
            3 * sh if np.isfinite(sh) else 10.0,
            3 * sz if np.isfinite(sz) else 10.0,
        )
    return search_minima(obs_list, near=near)


def _sensor_result(sid, k, x, unk, blocks_k, post, opt, converged, noise, down, others, raws):
    idx = unk.sensor(k)
    pose = x[idx[:6]].copy()
    pose[3] = np.mod(pose[3], 2 * np.pi)
    pose[5] = np.mod(pose[5] + np.pi, 2 * np.pi) - np.pi
    # rms of the unweighted residuals in nT
    sq = float(sum(np.sum(np.square(r)) for r in raws))
    n = 3 * sum(len(b.obs) for b in blocks_k)
    cov12 = post.sensor_cov[k]
    res = SensorResult(
        sid,
        pose,
        cov12[:6, :6],
        float(np.sqrt(sq / n)),
        n // 3,
        "ok",
        "",
        [b.obs.pass_name for b in blocks_k],
        x[idx[6:]].copy(),
        np.sqrt(np.diag(cov12))[6:],
        float(noise),
        int(down),
        float(post.chi2[k] / max(post.n_residuals[k] - 6, 1)),
    )
    res.alternatives = _distinct_minima([b.obs for b in blocks_k], pose, others, opt)
    res.fits = [
        Fit(b.obs.pass_name, b.obs.time_s, b.obs.b_nT, b.obs.b_nT + r)
        for b, r in zip(blocks_k, raws)
    ]
    nan6 = np.full((6, 6), np.nan)
    if not converged:
        return replace(res, cov=nan6, status="failed", note="the solver did not converge")
    if post.min_information[k] < opt.min_information or not np.all(np.isfinite(res.cov)):
        return replace(
            res,
            cov=nan6,
            status="unobservable",
            note=f"information matrix is singular (normalised eigenvalue "
            f"{post.min_information[k]:.1e}): the data cannot determine it",
        )
    sig_att = np.degrees(res.sigma[3:]).max()
    if (
        res.sigma_position_m > opt.unobservable_position_m
        or sig_att > opt.unobservable_attitude_deg
    ):
        return replace(
            res,
            cov=nan6,
            status="unobservable",
            note=f"sigma {res.sigma_position_m:.3g} m / {sig_att:.3g} deg: the data "
            "cannot determine this sensor",
        )
    if res.alternatives:
        p, d = res.alternatives[0]
        return replace(
            res,
            status="weak",
            note=f"ambiguous: another minimum at ({p[0]:.2f}, {p[1]:.2f}, {p[2]:.2f}) m "
            f"fits within delta chi-square {d:.1f}; a pass closer over the sensor "
            "would separate them",
        )
    if res.sigma_position_m > opt.target_position_m or sig_att > opt.target_attitude_deg:
        return replace(
            res,
            status="weak",
            note=f"sigma {res.sigma_position_m:.3g} m / {sig_att:.3g} deg above target "
            f"{opt.target_position_m} m / {opt.target_attitude_deg} deg",
        )
    return res


def _distinct_minima(obs, pose, others, opt):
    """Other minima that fit almost as well as ``pose``: each promising minimum of the search is
    refined by the paper's estimator, and kept if it stays away from the solution and its
    residual sum of squares is within ``ambiguity_chi2`` (in units of the noise variance)."""
    candidates = [
        p
        for p, d in others
        if d < 4 * opt.ambiguity_chi2 and np.linalg.norm(p[:3] - pose[:3]) > 1.0
    ]
    if not candidates:
        return []

    def refine(start):
        st = replace(
            opt,
            method="paper",
            start="paper",
            ambiguity_chi2=0.0,
            paper_start=tuple(np.concatenate([start[:3], np.degrees(start[3:])])),
        )
        s = solve(obs, st).sensors[0]
        return s.pose, s.rms_nT**2 * 3 * s.samples

    here, rss = refine(pose)
    s2 = rss / max(3 * sum(len(o) for o in obs) - 6, 1)
    out = []
    for c in candidates:
        p, rss_c = refine(c)
        d = (rss_c - rss) / s2
        if np.linalg.norm(p[:3] - here[:3]) > 1.0 and d < opt.ambiguity_chi2:
            out.append((p, float(d)))
    return out


def _shared_report(unk, x, post, sig, free):
    """Shared parameters with sigma, prior sigma, and whether the data determined them."""
    shared = unk.shared()
    sd = np.sqrt(np.diag(post.shared_cov))

    def entry(i, to_unit, unit):
        j = int(np.flatnonzero(shared == i)[0])
        if not free[i]:
            return {"value": 0.0, "unit": unit, "estimated": False}
        prior = sig[i] * to_unit
        s = sd[j] * to_unit
        determined = bool(np.isfinite(s) and s < 0.7 * prior)
        return {
            "value": float(x[i] * to_unit),
            "sigma": float(s),
            "prior_sigma": float(prior),
            "unit": unit,
            "estimated": True,
            "determined": determined,
            **(
                {}
                if determined
                else {"note": "not determined by the data: the estimate is the prior's"}
            ),
        }

    out = {"moment_scale_error": entry(unk.moment, 1.0, "relative")}
    for j, name in enumerate(unk.pass_names):
        idx = unk.passes(j)
        out[f"pass {name}"] = {
            PASS_NAMES[m].replace("_bias", "_bias_deg"): entry(idx[m], 180 / np.pi, "deg")
            for m in range(3)
        } | {"time_offset_s": entry(idx[3], 1.0, "s")}
    if any(not v.get("determined", True) for v in _leaves(out)):
        warnings.warn(
            "some shared parameters are not determined by the data (see solution.json"
            " 'shared'); their estimates are their priors",
            stacklevel=3,
        )
    return out


def _navigation_noise(unk, blocks, factor):
    """Per pass, the navigation noise (1-sigma) the weights used, and whether it was estimated
    from the residuals (pass.toml did not give it) or given."""
    out = {}
    for j, name in enumerate(unk.pass_names):
        noise = next(b.obs.noise for b in blocks if b.pass_index == j)
        sd = np.sqrt(noise.nav_variance() * np.repeat(factor[j], 3))
        given = noise.nav_given
        out[name] = {
            "position_m": float(sd[0]),
            "heading_deg": float(np.degrees(sd[3])),
            "attitude_deg": float(np.degrees(sd[4])),
            "position_source": "pass.toml" if given[0] else "estimated from the residuals",
            "attitude_source": "pass.toml" if given[1] else "estimated from the residuals",
        }
    return out


def _leaves(d):
    for v in d.values():
        if "value" in v:
            yield v
        else:
            yield from _leaves(v)


def _no_data(layout, ids):
    if layout is None:
        return []
    out = []
    for sid in layout.ids:
        if sid not in ids:
            pose = layout.pose[layout.index()[sid]].copy()
            out.append(
                SensorResult(
                    sid,
                    pose,
                    np.full((6, 6), np.nan),
                    np.nan,
                    0,
                    "unobservable",
                    "no coil-on samples for this sensor in any pass",
                )
            )
    return out


__all__ = ["N_SENSOR", "SensorResult", "Solution", "SolveSettings", "solve"]
