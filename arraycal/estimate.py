"""The joint estimator: one casadi NLP over every sensor of the array, from one or more passes.

Method ``paper`` (eqs. 9-10 of the paper): for each sensor the residual of sample i is

    r_i = B_s,calc(pose, nav_i) + C_g^s(pose) dB_mon(i) - (reading_i - mean coil-off reading)

i.e. the monitor fluctuation is removed inside the model, since C_g^s is unknown. The unknowns
are the 6 pose variables of every sensor (block structure: no residual couples two sensors), with
the paper's bounds. Variables are scaled to order one (positions in units of 10 m, angles in rad).

The uncertainty is the Gauss-Newton covariance at the solution, (J^T J)^-1 s^2 with s^2 the
residual variance of that sensor; a sensor whose information matrix is singular, or nearly so,
is reported ``unobservable`` with no sigma.
"""

import functools
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .errors import InputError
from .model import coil_field_sensor, world2sensor
from .search import search_start

_POSE_SCALE = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0])
_GOOD_STATUS = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass(frozen=True)
class SolveSettings:
    """Settings of ``solve``. Targets are on 1-sigma: 3-D position sigma and largest angle sigma."""

    method: str = "paper"
    start: str = "search"  # 'search' (grid + Wahba), 'layout', or 'paper' (fixed start below)
    paper_start: tuple = (0.0, 0.0, -31.0, 0.0, 0.0, 0.0)  # m, deg
    target_position_m: float = 0.05
    target_attitude_deg: float = 0.2
    max_iter: int = 500
    tol: float = 1e-10
    verbose: bool = False
    # a sensor is unobservable when its normalised information matrix has an eigenvalue below this
    min_information: float = 1e-10
    unobservable_position_m: float = 10.0
    unobservable_attitude_deg: float = 30.0


@dataclass
class SensorResult:
    """Estimate for one sensor: pose (6,) m/rad, covariance (6, 6) m/rad (NaN if unobservable)."""

    sensor_id: str
    pose: np.ndarray
    cov: np.ndarray
    rms_nT: float
    samples: int
    status: str
    note: str = ""
    passes: list = field(default_factory=list)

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

    def by_id(self):
        return {s.sensor_id: s for s in self.sensors}

    @property
    def converged(self):
        return self.return_status in _GOOD_STATUS


@functools.lru_cache(maxsize=16)
def _residual_function(coil):
    """casadi Function (pose, coil_pose, ampere_turns, dmon, b) -> residual (3,) for one sample."""
    pose, cp, dm, b = (ca.SX.sym(n, k) for n, k in (("pose", 6), ("cp", 6), ("dm", 3), ("b", 3)))
    at = ca.SX.sym("at")
    pose_c, cp_c = [pose[i] for i in range(6)], [cp[i] for i in range(6)]
    model = coil_field_sensor(pose_c, cp_c, coil, at)
    fluct = world2sensor(pose_c, [dm[i] for i in range(3)])
    r = ca.vertcat(*[model[i] + fluct[i] - b[i] for i in range(3)])
    return ca.Function("residual", [pose, cp, at, dm, b], [r])


def _block_residual(pose, obs_list):
    """Stacked residual (3 n,) of one sensor's observations, as a casadi expression of ``pose``."""
    parts = []
    for o in obs_list:
        f = _residual_function(o.coil).map(len(o), "serial")
        r = f(
            pose,
            ca.DM(o.coil_pose.T),
            ca.DM(o.ampere_turns[None, :]),
            ca.DM(o.dmon_nT.T),
            ca.DM(o.b_nT.T),
        )
        parts.append(ca.vec(r))
    return ca.vertcat(*parts)


def _block_function(obs_list):
    """casadi Function pose (6,) -> (stacked residual (3n,), its Jacobian (3n, 6)) of one sensor."""
    p = ca.MX.sym("pose", 6)
    r = _block_residual(p, obs_list)
    return ca.Function("block", [p], [r, ca.jacobian(r, p)])


def solve(observations, settings=SolveSettings(), layout=None):
    """Estimate every sensor's pose jointly from ``observations`` (see ``arraycal.prepare``).

    ``layout`` (optional ``Layout``) gives starting positions (and attitudes where known) when
    ``settings.start == 'layout'``, and lists sensors that have no data (reported unobservable).
    Returns a ``Solution``; check ``Solution.converged`` and each sensor's ``status``.
    """
    if settings.method != "paper":
        raise InputError(f"unknown method {settings.method!r} (available: paper)")
    blocks = {}
    for o in observations:
        blocks.setdefault(o.sensor_id, []).append(o)
    ids = list(blocks)
    starts = [_start(blocks[sid], sid, settings, layout) for sid in ids]
    if not ids:
        return Solution(_no_data(layout, ids), "No_Data", 0, settings)

    x = ca.MX.sym("x", 6 * len(ids))
    scale = np.tile(_POSE_SCALE, len(ids))
    objective, hessian = 0, []
    for k, sid in enumerate(ids):
        pose = x[6 * k : 6 * k + 6] * _POSE_SCALE
        r = _block_residual(pose, blocks[sid])
        jac = ca.mtimes(_block_function(blocks[sid])(pose)[1], ca.DM(np.diag(_POSE_SCALE)))
        objective += 0.5 * ca.sumsqr(r)
        hessian.append(ca.mtimes(jac.T, jac))
    # Gauss-Newton Hessian J^T J (block diagonal): positive semi-definite, cheap, exact at zero
    # residual; the exact Hessian of the mapped residuals costs ten times more per iteration
    lam_f, p_sym, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("p", 0), ca.MX.sym("lam_g", 0)
    hess_lag = ca.Function(
        "nlp_hess_l",
        [x, p_sym, lam_f, lam_g],
        [lam_f * ca.triu(ca.diagcat(*hessian))],
        ["x", "p", "lam_f", "lam_g"],
        ["triu_hess_gamma_x_x"],
    )
    lbx, ubx = _bounds(blocks, ids)
    opts = {
        "ipopt.print_level": 5 if settings.verbose else 0,
        "print_time": settings.verbose,
        "ipopt.sb": "yes",
        "ipopt.max_iter": settings.max_iter,
        "ipopt.tol": settings.tol,
        "ipopt.acceptable_tol": 1e-6,
        "hess_lag": hess_lag,
    }
    nlp = ca.nlpsol("arraycal", "ipopt", {"x": x, "f": objective}, opts)
    x0 = np.clip(np.concatenate(starts), lbx, ubx) / scale
    out = nlp(x0=x0, lbx=lbx / scale, ubx=ubx / scale)
    stats = nlp.stats()
    status = stats.get("return_status", "unknown")
    xs = np.asarray(out["x"]).ravel() * scale

    results = []
    for k, sid in enumerate(ids):
        results.append(
            _sensor_result(
                sid, xs[6 * k : 6 * k + 6], blocks[sid], settings, status in _GOOD_STATUS
            )
        )
    results += _no_data(layout, ids)
    return Solution(results, status, int(stats.get("iter_count", 0)), settings)


def _start(obs_list, sid, settings, layout):
    if settings.start == "paper":
        p = np.array(settings.paper_start, float)
        return np.concatenate([p[:3], np.radians(p[3:])])
    if settings.start == "layout" and layout is not None and sid in layout.ids:
        nominal = layout.pose[layout.index()[sid]]
        guess = search_start(obs_list)
        guess[:3] = nominal[:3]
        if np.all(np.isfinite(nominal[3:])):
            guess[3:] = nominal[3:]
        return guess
    return search_start(obs_list)


def _bounds(blocks, ids):
    """The paper's bounds, generalised: positions within 60 m of the tracks, below the coil."""
    lo, hi = [], []
    for sid in ids:
        cp = np.concatenate([o.coil_pose for o in blocks[sid]])
        xy_lo, xy_hi = cp[:, :2].min(axis=0) - 60.0, cp[:, :2].max(axis=0) + 60.0
        ztop = cp[:, 2].min() - 1.0
        lo.append([xy_lo[0], xy_lo[1], ztop - 300.0, -2 * np.pi, -np.pi / 2, -1.5 * np.pi])
        hi.append([xy_hi[0], xy_hi[1], ztop, 4 * np.pi, np.pi / 2, 1.5 * np.pi])
    return np.concatenate(lo), np.concatenate(hi)


def _sensor_result(sid, pose, obs_list, settings, converged):
    r, jac = (np.asarray(v) for v in _block_function(obs_list)(pose))
    r = r.ravel()
    n = r.size
    rms = float(np.sqrt(np.mean(r**2)))
    pose = pose.copy()
    pose[3] = np.mod(pose[3], 2 * np.pi)
    pose[5] = np.mod(pose[5] + np.pi, 2 * np.pi) - np.pi
    passes = [o.pass_name for o in obs_list]
    samples = n // 3
    nan_cov = np.full((6, 6), np.nan)
    if not converged:
        return SensorResult(
            sid, pose, nan_cov, rms, samples, "failed", "the solver did not converge", passes
        )
    info = jac.T @ jac
    d = np.sqrt(np.diag(info))
    if n <= 6 or np.any(d == 0):
        return SensorResult(
            sid, pose, nan_cov, rms, samples, "unobservable", "too few samples", passes
        )
    normalised = info / np.outer(d, d)
    eig = np.linalg.eigvalsh(normalised)
    if eig[0] < settings.min_information:
        return SensorResult(
            sid,
            pose,
            nan_cov,
            rms,
            samples,
            "unobservable",
            f"information matrix is singular (normalised eigenvalue {eig[0]:.1e})",
            passes,
        )
    s2 = float(r @ r) / (n - 6)
    cov = np.linalg.inv(normalised) / np.outer(d, d) * s2
    res = SensorResult(sid, pose, cov, rms, samples, "ok", "", passes)
    sig_att = np.degrees(res.sigma[3:]).max()
    if (
        res.sigma_position_m > settings.unobservable_position_m
        or sig_att > settings.unobservable_attitude_deg
    ):
        return replace(
            res,
            cov=nan_cov,
            status="unobservable",
            note=f"sigma {res.sigma_position_m:.3g} m / {sig_att:.3g} deg: the data "
            "cannot determine this sensor",
        )
    if res.sigma_position_m > settings.target_position_m or sig_att > settings.target_attitude_deg:
        return replace(
            res,
            status="weak",
            note=f"sigma {res.sigma_position_m:.3g} m / {sig_att:.3g} deg above target "
            f"{settings.target_position_m} m / {settings.target_attitude_deg} deg",
        )
    return res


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
