"""The joint estimator: one casadi NLP over every sensor of the array, from one or more passes.

Method ``full`` (the default) estimates, with every sensor's pose: its per-axis scale and
non-orthogonality (self-calibration), the coil moment scale, each pass's navigation attitude
biases and clock offset (shared by all sensors on the navigation's clock) and, per pass, the
offset and drift of each own clock (a sensor the layout says logs on its own clock, or a group
of sensors sharing one), each with a prior from the equipment's figures (``arraycal.noise``).
Samples are weighted by their own covariance, sensor and monitor noise plus navigation noise
propagated through the model (a sample close under the coil, where the gradient is steep, is
noisier), with a Huber loss on the whitened residuals; both by iteratively reweighted
Gauss-Newton on one NLP.

Method ``paper`` is eqs. 9-10 of the paper: pose only, unit weights, no priors.

The uncertainty is the posterior covariance (``arraycal.covariance``): the undamped J^T W J at
the solution plus the priors, shared parameters marginalised, scaled up by the residual variance
where the fit is worse than the noise model says. A sensor whose information matrix is singular,
or nearly so, is ``unobservable`` with no sigma.
"""

import warnings
from dataclasses import replace

import numpy as np

from .clocks import clock_at_bound, clock_notes, clock_parameters, unsplit
from .covariance import line_trend_consider, posterior, trend_pulls
from .errors import InputError
from .frames import pose_m_deg
from .gates import at_bound, check_fits, diagnose
from .joint import JointNLP
from .kernels import blas_single_threaded
from .moved import movement_tests
from .navcorr import with_epochs
from .nlp import PASS_NAMES, Samples
from .problem import Problem
from .results import (
    GOOD_STATUS,
    Fit,
    NavigationNoise,
    PassParameters,
    SensorResult,
    SharedParameter,
    Solution,
)
from .settings import SolveSettings
from .starts import searched_starts, window, window_radius_m
from .weighting import identity, initial_noise, reweight

METHODS = ("full", "paper")


def solve(
    observations,
    settings=None,
    layout=None,
    progress=None,
    *,
    starts=None,
    clock_reference=None,
    monitor=False,
):
    """Estimate every sensor's pose jointly from ``observations`` (see ``arraycal.prepare``).

    ``layout`` (optional ``Layout``) gives starting positions (and attitudes where known) when
    ``settings.start`` is 'layout' (or None: the default, 'layout' where a layout is given), a
    prior with its sigmas (method ``full``), the sensors on clocks of their own (its
    ``clock``), and lists sensors that have no data (reported unobservable).
    ``clock_reference`` ({(clock, pass name): s}) fixes own clocks' drifts' reference times
    (``Problem.build``); with ``monitor`` own clocks are fitted to their monitor fluctuation too
    (their ``dmon_rate``, to first order: ``arraycal.api.solve_passes`` asks for it last).
    ``progress(done, total)`` hears of each iteratively reweighted round. ``starts`` maps
    sensor ids to starting poses, best first, with their delta chi-square ([(pose (6,),
    dchi2), ...]: a previous solution's pose and alternatives): no search. Returns a
    ``Solution``; check ``Solution.converged`` and each sensor's ``status``. ``observations``
    may be a function that returns them (``arraycal.rounds``): then the solve holds them only
    until it has windowed them (400 sensors: 0.5 GB of readings the joint solve does not use),
    and calls it again where a sensor moved between passes and is solved pass by pass.
    """
    made = observations if callable(observations) else lambda: observations

    def source():  # (a list of its own)
        return [o if monitor else replace(o, dmon_rate=None) for o in made()]

    with blas_single_threaded():
        return _solve(
            source,
            settings,
            layout,
            progress,
            clock_reference=clock_reference,
            given=starts,
        )


def _solve(source, settings, layout, progress, *, clock_reference=None, given=None):
    """``solve`` of the observations ``source()`` returns (``solve``'s docstring)."""
    observations = source()
    given = given or {}
    settings = settings or SolveSettings()
    if settings.start is None:
        settings = replace(settings, start="search" if layout is None else "layout")
    if settings.method not in METHODS:
        raise InputError(f"unknown method {settings.method!r} (available: {', '.join(METHODS)})")
    opt = settings.effective()
    ids = list(dict.fromkeys(o.sensor_id for o in observations))
    if not ids:
        return Solution(_no_data(layout, ids), "No_Data", 0, settings)
    searched = searched_starts(observations, ids, opt, layout, given=given)
    starts = {sid: found[0][0] for sid, found in searched.items()}
    kept = window(observations, starts, opt, consume=True)  # (``solve``'s docstring)
    problem = Problem.build(kept, opt, layout=layout, clock_reference=clock_reference)
    del observations, kept
    unk, free, mu = problem.unknowns, problem.free, problem.mean
    x0 = np.zeros(unk.n)
    for k, sid in enumerate(ids):
        x0[unk.sensor(k)[:6]] = starts[sid]
    lbx = np.where(free, problem.lower, mu)
    ubx = np.where(free, problem.upper, mu)
    x0 = np.clip(np.where(free, x0, mu), lbx, ubx)
    samples = Samples(problem.blocks)
    nlp = JointNLP(
        samples, unk, np.where(free, mu, 0.0), np.where(free, problem.sigma, np.inf), opt=opt
    )

    sensor_sigma = [initial_noise(problem, k, opt) for k in range(len(ids))]
    nav_factor = np.ones((len(unk.pass_names), 2))
    if opt.nav_weighting:
        weights, _, _, nav_factor, unhuber = reweight(
            problem, samples, x0, sensor_sigma, opt=opt, robust=False, reject=opt.robust
        )
    else:
        weights = identity(samples, sensor_sigma)
    status, iterations, irls = "unknown", 0, 0
    x = x0
    down = np.zeros(len(ids), int)
    for irls in range(1, opt.irls_iterations + 1):  # noqa: B007  (irls is reported)
        x, status, its = nlp.solve(x, lbx, ubx, weights)
        iterations += its
        if progress:
            progress(irls, None)
        if opt.method == "paper" or status not in GOOD_STATUS:
            break
        new, sensor_sigma, down, nav_factor, unhuber = reweight(
            problem, samples, x, sensor_sigma, opt=opt, robust=opt.robust
        )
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

    checks, bounded = None, []
    if opt.method == "full" and status in GOOD_STATUS:
        checks = check_fits(problem, samples, x, weights, unhuber=unhuber)  # the last, at x
        bounded = at_bound(problem, x, lbx, ubx)
    gather, pulls = trend_pulls(problem, samples, weights)
    h, grad, sq = samples.linearised_normals(x, weights, each=gather)
    post = posterior(problem, list(zip(h, sq)), factor, min_information=opt.min_information)
    trend = line_trend_consider(problem, pulls, normals=h, sensor_cov=post.sensor_cov)
    post.sensor_cov = [c + e for c, e in zip(post.sensor_cov, trend)]
    if opt.nav_weighting:  # the navigation noise every sensor shares at an epoch
        with_epochs(
            post, problem, samples, x=x, weights=weights, nav_factor=nav_factor, normals=h, opt=opt
        )
    moves = [None] * len(ids)
    if opt.method == "full" and status in GOOD_STATUS and len(unk.pass_names) > 1:
        dof = np.maximum(post.n_residuals - 12, 1)
        moves = movement_tests(problem, h, grad, np.maximum(post.chi2 / dof, 1.0))
        moved = {sid: m for sid, m in zip(ids, moves) if m is not None and m.moved}
        if moved and not opt.assume_fixed:
            return _solve_moved(
                source(), settings, layout, progress, moved=moved, reference=clock_reference
            )
    raws = samples.split(samples.raw_residual(x))
    converged = status in GOOD_STATUS
    results = [
        _sensor_result(
            problem,
            k,
            x,
            post,
            opt=opt,
            converged=converged,
            noise=sensor_sigma[k],
            down=down[k],
            others=searched[sid][1:],
            raws=[raws[i] for i in problem.block_rows(k)],
        )
        for k, sid in enumerate(ids)
    ]
    if checks is not None:
        results = _gated(results, problem, checks, bounded)
    results = [replace(r, movement=m) for r, m in zip(results, moves)] + results[len(moves) :]
    moment, passes, clocks = _shared_report(
        problem, x, post, nav_factor if opt.nav_weighting else None, bounded=bounded
    )
    if converged:
        results = clock_notes(results, clocks, post)
    results += _no_data(layout, ids)
    return Solution(results, status, iterations, settings, moment, passes, irls, clocks)


def _sensor_result(problem, k, x, post, *, opt, converged, noise, down, others, raws):
    """Sensor k's result: its pose, covariance and status, from the solution ``x``, the
    posterior ``post``, its noise estimate, down-weighted samples, the search's other minima
    and its raw residuals per block."""
    idx = problem.unknowns.sensor(k)
    blocks_k = problem.by_sensor[k]
    pose = x[idx[:6]].copy()
    pose[3] = np.mod(pose[3], 2 * np.pi)
    pose[5] = np.mod(pose[5] + np.pi, 2 * np.pi) - np.pi
    # rms of the unweighted residuals in nT
    sq = float(sum(np.sum(np.square(r)) for r in raws))
    n = 3 * sum(len(b.obs) for b in blocks_k)
    cov12 = post.sensor_cov[k]
    res = SensorResult(
        problem.sensor_ids[k],
        pose,
        cov12[:6, :6],
        rms_nT=float(np.sqrt(sq / n)),
        samples=n // 3,
        passes=list(dict.fromkeys(b.obs.pass_name for b in blocks_k)),
        calibration=x[idx[6:]].copy(),
        calibration_sigma=np.sqrt(np.diag(cov12))[6:],
        noise_nT=float(noise),
        downweighted=int(down),
        chi2_per_dof=float(post.chi2[k] / max(post.n_residuals[k] - 6, 1)),
    )
    res.alternatives = _distinct_minima([b.obs for b in blocks_k], pose, others, opt)
    res.fits = _fits_by_pass(blocks_k, raws)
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
    sig_att = res.sigma_attitude_deg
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
    if not opt.target.meets(res.sigma_position_m, sig_att):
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
            paper_start=tuple(pose_m_deg(start)),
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


def _solve_moved(observations, settings, layout, progress, *, moved, reference=None):
    """Solve again with one pose per pass for each sensor in ``moved`` ({id: Movement}); report
    its latest pass's pose as ``moved``, every pass's in ``pass_poses``."""
    split = [
        replace(o, sensor_id=f"{o.sensor_id}@{o.pass_name}") if o.sensor_id in moved else o
        for o in observations
    ]
    if layout is not None:
        ids, index = [], []
        for k, sid in enumerate(layout.ids):
            names = [None]
            if sid in moved:
                names = list(dict.fromkeys(o.pass_name for o in observations if o.sensor_id == sid))
            for name in names:
                ids.append(sid if name is None else f"{sid}@{name}")
                index.append(k)
        layout = layout.subset(index, ids)
    sol = _solve(
        lambda: split,
        replace(settings, assume_fixed=True),
        layout,
        progress,
        clock_reference=reference,
    )
    out, parts = [], {}
    for s in sol.sensors:
        sid, _, name = s.sensor_id.partition("@")
        if sid in moved and name:
            parts.setdefault(sid, []).append((name, s))
        else:
            out.append(s)
    for sid, m in moved.items():
        pieces = parts.get(sid, [])
        if not pieces:
            continue
        name, last = pieces[-1]
        first = pieces[0][0]
        d = m.change[name]
        note = (
            f"moved between passes: in {name} it is {np.linalg.norm(d[:3]):.3g} m and "
            f"{np.degrees(np.abs(d[3:])).max():.3g} deg from where it was in {first} (chi-square "
            f"{m.statistic:.4g} on {m.dof} dof, p = {m.p_value:.1e}); this is its pose in {name} "
            "alone, every pass's pose is in solution.json (--assume-fixed fits one pose to all)"
        )
        status = "moved" if last.status in ("ok", "weak") else last.status
        if status != "moved":
            note = f"{last.note}; {note}"
        out.append(
            replace(
                last,
                sensor_id=sid,
                status=status,
                note=note,
                passes=[n for n, _ in pieces],
                pass_poses=[(n, s.pose, s.cov, s.status) for n, s in pieces],
                movement=m,
            )
        )
    order = {sid: i for i, sid in enumerate(dict.fromkeys(o.sensor_id for o in observations))}
    out.sort(key=lambda s: order.get(s.sensor_id, len(order)))
    return replace(sol, sensors=out, settings=settings, clocks=unsplit(sol.clocks))


def _gated(results, problem, checks, bounded):
    """Results with the goodness-of-fit gates applied (``arraycal.gates``): a sensor whose
    residuals fail them, or whose fit shares a parameter held at its bound, is ``misfit``."""
    unk = problem.unknowns
    notes = diagnose(checks, problem.sensor_ids)
    held = {}
    for i in bounded:
        on_clock = clock_at_bound(problem, i)
        if on_clock is not None:
            for k in on_clock[1]:
                held.setdefault(k, []).append(on_clock[0])
            continue
        j = next((j for j in range(len(unk.pass_names)) if i in unk.passes(j)), None)
        what = (
            "the coil moment scale"
            if i == unk.moment
            else f"{PASS_WORDS[list(unk.passes(j)).index(i)]} of pass {unk.pass_names[j]}"
        )
        for k, bs in enumerate(problem.by_sensor):
            if j is None or any(b.pass_index == j for b in bs):
                held.setdefault(k, []).append(what)
    out = []
    for k, res in enumerate(results[: len(checks)]):
        res = replace(res, fit=checks[k])
        if res.status in ("ok", "weak") and (checks[k].failed or k in held):
            note = notes.get(res.sensor_id, "misfit")
            if k in held:
                note = (
                    f"misfit: {' and '.join(held[k])} sits at its bound: the data ask for more "
                    "than the bound allows, so the fit is biased (check the coil's turns, "
                    "sides and current, the navigation's attitude and the clocks)"
                    + ("; " + note.removeprefix("misfit: ") if checks[k].failed else "")
                )
            res = replace(res, status="misfit", note=note)
        out.append(res)
    return out + results[len(checks) :]


PASS_WORDS = ("the heading bias", "the pitch bias", "the roll bias", "the clock offset")


def _shared_report(problem, x, post, nav_factor, *, bounded=()):
    """The moment scale's ``SharedParameter``, each pass's ``PassParameters`` (with the
    navigation noise its weights used, where ``nav_factor`` (passes, 2) is given) and each own
    clock's ``ClockParameters``."""
    unk, sig, free = problem.unknowns, problem.sigma, problem.free
    shared = unk.shared()
    sd = np.sqrt(np.diag(post.shared_cov))

    def entry(i, to_unit, unit):
        j = int(np.flatnonzero(shared == i)[0])
        if not free[i]:
            return SharedParameter(unit, estimated=False)
        prior = sig[i] * to_unit
        s = sd[j] * to_unit
        return SharedParameter(
            unit,
            estimated=True,
            value=float(x[i] * to_unit),
            sigma=float(s),
            prior_sigma=float(prior),
            determined=bool(np.isfinite(s) and s < 0.7 * prior),
            at_bound=i in bounded,
        )

    moment = entry(unk.moment, 1.0, "relative")
    passes = []
    for j, name in enumerate(unk.pass_names):
        idx = unk.passes(j)
        deg = [entry(idx[m], 180 / np.pi, "deg") for m in range(len(PASS_NAMES) - 1)]
        nav = (
            None if nav_factor is None else _navigation_noise(problem.pass_noise[j], nav_factor[j])
        )
        passes.append(PassParameters(name, *deg, entry(idx[3], 1.0, "s"), nav))
    clocks = clock_parameters(problem, lambda i: entry(i, 1.0, "s"), lambda i: entry(i, 1e6, "ppm"))
    named = [("the coil moment scale", moment)]
    named += [
        (f"{w} of pass {p.pass_name}", q) for p in passes for w, q in zip(PASS_WORDS, p.parameters)
    ]
    for c in clocks:  # a drift (unnamed) often left to its prior: seen for a minute or two
        named += [(f"the offset of clock {c.clock} in {c.pass_name}", c.offset), (None, c.drift)]
    for w, q in named:
        if q.at_bound:
            warnings.warn(
                f"{w or 'a clock drift'} sits at its bound ({q.value:.4g} {q.unit}): the fits "
                "that share it are marked misfit",
                stacklevel=3,
            )
    if vague := [w for w, q in named if w and q.estimated and not q.determined]:
        warnings.warn(
            f"not determined by the data, so left at their priors: {', '.join(vague)} "
            "(solution.json 'shared' and 'clocks'; the sensors' sigmas carry their priors)",
            stacklevel=3,
        )
    return moment, passes, clocks


def _navigation_noise(noise, factor):
    """The navigation noise (1-sigma) a pass's weights used: its ``NoiseSpec``'s figures scaled
    by the variance factors (position, attitude) estimated where pass.toml did not give them."""
    sd = np.sqrt(noise.nav_variance() * np.repeat(factor, 3))
    given = noise.nav_given
    return NavigationNoise(
        position_m=float(sd[0]),
        heading_deg=float(np.degrees(sd[3])),
        attitude_deg=float(np.degrees(sd[4])),
        position_estimated=not given[0],
        attitude_estimated=not given[1],
    )


def _no_data(layout, ids):
    if layout is None:
        return []
    return [
        SensorResult(
            sid,
            layout.pose[layout.index()[sid]].copy(),
            np.full((6, 6), np.nan),
            status="unobservable",
            note="no coil-on samples for this sensor in any pass",
        )
        for sid in layout.ids
        if sid not in ids
    ]


__all__ = ["METHODS", "solve", "window_radius_m"]


def _fits_by_pass(blocks, raws):
    """One ``Fit`` per pass of a sensor's blocks (a pass may be cut into lines)."""
    parts = {}
    for b, r in zip(blocks, raws):
        parts.setdefault(b.obs.pass_name, []).append((b.obs.time_s, b.obs.b_nT, b.obs.b_nT + r))
    return [
        Fit(name, *(np.concatenate([p[i] for p in ps]) for i in range(3)))
        for name, ps in parts.items()
    ]
