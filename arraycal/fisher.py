"""Fisher information and the Cramer-Rao bound of a survey, before it is sailed.

The information comes from the estimator's own pieces: the same forward model and residual
(``arraycal.nlp``), the same whitening (sensor and monitor noise plus navigation noise
propagated through the model, at the nominal track), the same priors and the same
marginalisation of the self-calibration and shared parameters (``arraycal.covariance``). For
planned lines the coil is taken level, on the line at the planned speed, heading along it;
sensors at their nominal pose, level with heading 0 where the attitude is unknown (with
isotropic sensor noise the position information hardly depends on it).

The predicted covariance is the inverse of the information: a lower bound on the estimator's
covariance, reached when the errors are those of the noise model. Unmodelled systematic errors
(sensor non-linearity, an imperfect monitor) make the real spread larger.
"""

from dataclasses import replace

import numpy as np

from .covariance import posterior
from .nlp import N_BLOCK, kernels, navigation_covariance
from .prepare import Observations
from .problem import Problem, block_prior_sigma, reading_sigma
from .results import Prediction
from .settings import SolveSettings
from .starts import window_radius_m
from .weighting import reading_whitening

STEPS_PER_DEPTH = 6  # information sums are evaluated on this many samples per depth
# a planned sample at the window's edge is within it: a candidate line's end lies at its
# reach from the sensor it was made for (run-in and window both 2 depths), where the last
# digits of the poses (another machine's arithmetic) would take it or leave it, and with it
# a sixth of a depth's information
REACH_SLACK = 1 + 1e-9


def along_line(line, ks, ids, poses, *, survey, reach, pass_name="plan"):
    """Noise-free ``Observations`` of the sensors ``ks`` (indices into ``ids`` and ``poses``,
    nominal poses (K, 6) m/rad) along a straight coil-on ``line`` ((x0, y0), (x1, y1)) m, each
    with only the samples the solver would fit (within its window, ``reach`` (K,) m), every
    ``1 / STEPS_PER_DEPTH`` of its depth (or every sample, if they are farther apart): a list of
    (Observations or None where the line does not come within reach, the number of samples
    each stands for). The sensors' samples are made together, their arrays views of one array
    per field (a planner asks for 100 thousand pairs: made one by one, they were a fifth of its
    time)."""
    ks = np.asarray(ks, int)
    if not ks.size:
        return []
    (x0, y0), (x1, y1) = line
    length = float(np.hypot(x1 - x0, y1 - y0))
    d = np.array([x1 - x0, y1 - y0]) / length
    steps = np.maximum(survey.step_m, (survey.coil_z_m - poses[ks, 2]) / STEPS_PER_DEPTH)
    # samples from the start, short of the end: a line of a whole number of steps (a
    # candidate's length is a number of depths, its step a sixth of a depth) has no sample at
    # its end, whatever the last digits of its ends (``REACH_SLACK``)
    counts = np.ceil(length / steps - 1e-9).astype(int)
    of = np.repeat(np.arange(ks.size), counts)  # each sample's sensor
    s = (np.arange(of.size) - (np.cumsum(counts) - counts)[of]) * steps[of]
    x, y = x0 + s * d[0], y0 + s * d[1]
    keep = np.hypot(x - poses[ks, 0][of], y - poses[ks, 1][of]) <= reach[ks][of]
    n = np.bincount(of[keep], minlength=ks.size)
    valid = ~(n * steps < 10 * survey.step_m)  # the solver's minimum of 10 samples
    keep &= valid[of]
    n = np.where(valid, n, 0)
    coil_pose = np.zeros((int(keep.sum()), 6))
    coil_pose[:, 0], coil_pose[:, 1] = x[keep], y[keep]
    coil_pose[:, 2] = survey.coil_z_m
    coil_pose[:, 3] = np.arctan2(d[0], d[1])  # heading clockwise from north
    rate = np.zeros_like(coil_pose)
    rate[:, :2] = survey.speed_mps * d
    time = s[keep] / survey.speed_mps
    ampere_turns = np.full(len(time), survey.ampere_turns)
    zeros = np.zeros((len(time), 3))
    n_off = survey.background_samples(1)
    stops = np.cumsum(n)
    out = []
    for q, (k, a, b) in enumerate(zip(ks, stops - n, stops)):
        obs = None
        if valid[q]:
            obs = Observations(
                ids[k],
                pass_name,
                survey.coil,
                time[a:b],
                coil_pose[a:b],
                rate[a:b],
                ampere_turns[a:b],
                zeros[a:b],
                zeros[a:b],
                np.zeros(3),
                n_off,
                True,
                survey.noise,
            )
        out.append((obs, steps[q] / survey.step_m))
    return out


def nominal_pose(layout_pose):
    """Poses (K, 6) for prediction: the layout's, level with heading 0 where attitude is NaN."""
    pose = np.array(layout_pose, float)
    pose[:, 3:] = np.where(np.isfinite(pose[:, 3:]), pose[:, 3:], 0.0)
    return pose


def line_information(lines, ids, poses, survey, *, pass_name="plan", settings=None, cache=None):
    """Information each line gives each sensor it reaches: a list (one per line) of
    {k: (Observations, (20, 20))}, the Gauss-Newton normal matrix over the block unknowns (sensor
    k's 12, moment scale, the pass's 4, background error 3; ``arraycal.nlp``). ``cache``, a dict
    the caller keeps for the same sensors, poses, survey, pass and settings, holds each (line,
    sensor) pair's once made (a planner scores many designs that share lines: the 100-sensor
    initial plan asked for 98,575 pairs, 40,219 of them distinct).

    The sum over samples is evaluated on every ``1 / STEPS_PER_DEPTH`` of the sensor's depth (or
    every sample, if they are farther apart) and scaled by the number of samples each stands
    for: the summand varies on the scale of the depth, so this changes the information by well
    under 1 % (``tests/test_fisher.py``) at a fraction of the cost."""
    poses = nominal_pose(poses)  # unknown attitudes: level, heading 0
    settings = settings or SolveSettings()
    reach = np.array([window_radius_m(survey.coil_z_m - p[2], settings) for p in poses])
    reach *= REACH_SLACK
    cache = {} if cache is None else cache
    wanted = []  # (line index, sensor, key) of every pair within reach
    pairs = []  # (key, Observations, weight) of the pairs made here
    for j, line in enumerate(lines):
        near = np.flatnonzero(segment_distance(line, np.asarray(poses)[:, :2]) <= reach)
        keys = [(*line[0], *line[1], int(k)) for k in near]
        wanted += zip([j] * len(keys), near, keys)
        todo = [(k, key) for k, key in zip(near, keys) if key not in cache]
        made = along_line(
            line, [k for k, _ in todo], ids, poses, survey=survey, reach=reach, pass_name=pass_name
        )
        for (_, key), (obs, weight) in zip(todo, made):
            cache[key] = None  # (out of reach: None)
            if obs is not None:
                pairs.append((key, obs, weight))
    normals = observation_information([(obs, poses[key[-1]]) for key, obs, _ in pairs])
    for (key, obs, weight), normal in zip(pairs, normals):
        cache[key] = (obs, weight * normal)
    out = [{} for _ in lines]
    for j, k, key in wanted:
        if cache[key] is not None:
            out[j][k] = cache[key]
    return out


def segment_distance(line, xy):
    """Horizontal distance (m) from points ``xy`` (N, 2) to the segment ``line`` ((x0, y0),
    (x1, y1)), as (N,)."""
    a, b = np.asarray(line[0], float), np.asarray(line[1], float)
    ab = b - a
    t = np.clip((np.asarray(xy, float) - a) @ ab / max(ab @ ab, 1e-12), 0.0, 1.0)
    return np.linalg.norm(a + t[:, None] * ab - xy, axis=1)


def observation_information(pairs):
    """Normal matrices (20, 20) of noise-free observations, one per (Observations, pose (6,)),
    at the pose with zero errors: J^T C^-1 J with C the sensor noise plus the navigation noise
    propagated through the model, as the estimator weights them."""
    if not pairs:
        return []
    n = np.array([len(o) for o, _ in pairs])
    total = int(n.sum())

    def cat(name):
        return np.concatenate([getattr(o, name) for o, _ in pairs]).reshape(total, -1)

    z = np.zeros((total, N_BLOCK))  # every sample its own "block": the pose, zero errors
    z[:, :6] = np.repeat(np.array([p for _, p in pairs]), n, axis=0)
    data = [cat(k) for k in ("coil_pose", "coil_rate", "ampere_turns", "dmon_nT")]
    kern = kernels(pairs[0][0].coil)
    each = np.arange(total)
    eye = np.tile(np.eye(3).ravel(), (total, 1))
    _, jt = kern.run("linearised", z, each, *data, np.zeros((total, 3)), eye)
    _, jn = kern.run("navigation", z, each, *data, np.zeros((total, 3)))
    # every sample's noise (its observations') at once: one whitening, not one a pair
    noises = {}  # (by identity: hashing a NoiseSpec a pair took longer than the rest)
    for o, _ in pairs:
        key = (id(o.noise), o.has_monitor)
        if key not in noises:
            noises[key] = (o.noise.nav_variance(), reading_sigma(o.noise, o.has_monitor))
    var, sigma = zip(*[noises[(id(o.noise), o.has_monitor)] for o, _ in pairs])
    cov = navigation_covariance(jn.reshape(-1, 3, 6), np.repeat(np.array(var), n, axis=0))
    w = reading_whitening(cov, np.repeat(np.array(sigma, float), n)).reshape(-1, 3, 3)
    jw = np.einsum("nij,njk->nik", w, jt.reshape(-1, 3, N_BLOCK)).reshape(-1, N_BLOCK)
    ends = 3 * np.cumsum(n)
    return [jw[a:b].T @ jw[a:b] for a, b in zip(ends - 3 * n, ends)]


def predict(information, layout, settings=None, pose_prior_info=None):
    """Cramer-Rao bound of every layout sensor from the information of sailed or planned lines.

    ``information``: ``line_information`` results (their observations name the pass each line
    belongs to); ``layout`` the nominal ``Layout`` (its sigmas are the position prior, as in
    ``solve``); ``pose_prior_info`` (K, 6, 6) optional prior information on each pose (an
    earlier solve's inverse covariance). Self-calibration and shared parameters are estimated
    with the equipment's priors and marginalised, exactly as ``solve`` reports its covariance.
    A sensor that no line reaches keeps its prior (NaN without one). A sensor the layout puts on
    a clock of its own has that clock's offset as a further unknown per pass (``Problem``): lines
    over it in one direction only leave its position along them to the priors.
    """
    settings = (settings or SolveSettings()).effective()
    ids = list(layout.ids)
    pairs = [(k, obs, normal) for info in information for k, (obs, normal) in info.items()]
    seen = sorted({k for k, _, _ in pairs})
    cov = np.full((len(ids), 6, 6), np.nan)
    if pose_prior_info is not None:
        for k in set(range(len(ids))) - set(seen):
            if np.all(np.isfinite(pose_prior_info[k])) and np.linalg.det(pose_prior_info[k]) > 0:
                cov[k] = np.linalg.inv(pose_prior_info[k])
    if not seen:
        return Prediction(ids, cov)
    passes = list(dict.fromkeys(obs.pass_name for _, obs, _ in pairs))
    lines = {
        p: sum(any(o.pass_name == p for o, _ in info.values()) for info in information)
        for p in passes
    }
    # one block per sensor and pass: its lines share the pass's background, and its error
    groups = {}
    for k, obs, normal in pairs:
        key = (k, obs.pass_name)
        groups[key] = (obs, groups[key][1] + normal) if key in groups else (obs, normal)
    # a line's observations count its own two backgrounds; the pass records lines + 1
    observations = [
        replace(obs, n_off=int(obs.n_off * (lines[p] + 1) / 2))
        for (_, p), (obs, _) in groups.items()
    ]
    # an own clock's offset is an unknown of the prediction (its drift is not: planned lines
    # have no times in a pass)
    problem = Problem.build(
        observations, settings, layout=layout, sensor_ids=[ids[k] for k in seen], drift=False
    )
    normals = [(normal, 0.0) for _, normal in groups.values()]
    prior = None if pose_prior_info is None else np.asarray(pose_prior_info)[seen]
    post = posterior(
        problem,
        normals,
        lambda chi2, dof: 1.0,
        min_information=settings.min_information,
        pose_prior_info=prior,
    )
    for i, k in enumerate(seen):
        cov[k] = post.sensor_cov[i][:6, :6]
    return Prediction(ids, cov)


def sensor_prior_information(survey, sigma_hz_m=(np.nan, np.nan), pose_prior_info=None):
    """Prior information (20, 20) of one sensor's block, for ``quick_cov``: the equipment's
    priors on self-calibration, shared parameters and the background error (that of one line's
    backgrounds: a bound, a pass of several lines records more), the layout's on position, and
    an earlier solve's pose information."""
    noise = survey.noise
    reading = np.hypot(noise.sensor_nT, noise.monitor_nT)  # planned with a monitor
    sig = block_prior_sigma(
        noise,
        background_nT=reading / np.sqrt(survey.background_samples(1)),
        sigma_hz_m=sigma_hz_m,
    )
    info = np.diag(np.where(np.isfinite(sig) & (sig > 0), 1.0 / np.square(sig), 0.0))
    if pose_prior_info is not None and np.all(np.isfinite(pose_prior_info)):
        info[:6, :6] += pose_prior_info
    return info


def quick_cov(information, min_information=SolveSettings.min_information):
    """Pose covariance (6, 6) of one sensor from its block information (20, 20) alone: the
    shared parameters marginalised with that sensor's data and their priors only, so a little
    larger than the joint bound of ``predict`` (which pools every sensor). NaN where singular
    (``solve``'s ``min_information`` on the smallest eigenvalue of the normalised matrix, here
    by its Cholesky pivots: ``_pivots_at_least``). Also takes a stack (N, 20, 20) and returns
    (N, 6, 6), each matrix's the same as it alone would give."""
    m = np.asarray(information, float)
    stack = m.reshape(-1, *m.shape[-2:])
    d = np.sqrt(np.maximum(np.einsum("nii->ni", stack), 0.0))
    out = np.full((len(stack), 6, 6), np.nan)
    ok = np.flatnonzero(np.all(d > 0, axis=1))
    if ok.size:
        dd = d[ok][:, :, None] * d[ok][:, None, :]
        scaled = (stack if ok.size == len(stack) else stack[ok]) / dd
        good = _pivots_at_least(scaled, np.sqrt(min_information))
        # the inverse's pose columns alone (the same numbers as the whole inverse's, in 2/3
        # of its time)
        kept = slice(None) if good.all() else good
        pose = np.linalg.solve(scaled[kept], _POSE_COLUMNS)[:, :6, :]
        out[ok[good]] = pose / dd[kept, :6, :6]
    return out.reshape(*m.shape[:-2], 6, 6)


_POSE_COLUMNS = np.eye(N_BLOCK)[:, :6]


def _pivots_at_least(stack, floor):
    """(N,) whether each matrix of ``stack`` (N, n, n) has a Cholesky factor whose pivots are
    all at least ``floor``: the smallest pivot squared bounds the smallest eigenvalue from
    above, so a matrix with a smaller one is singular, and one with no factor is not positive
    definite. Each matrix judged alone (numpy refuses a whole stack where one has no factor:
    its halves are tried in turn)."""
    try:
        return np.einsum("nii->ni", np.linalg.cholesky(stack)).min(axis=1) >= floor
    except np.linalg.LinAlgError:
        if len(stack) == 1:
            return np.zeros(1, bool)
        h = len(stack) // 2
        return np.concatenate(
            [_pivots_at_least(stack[:h], floor), _pivots_at_least(stack[h:], floor)]
        )
