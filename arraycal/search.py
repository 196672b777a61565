"""Starting poses without a prior: grid search over position, closed-form attitude (Wahba).

For a candidate sensor position p the model predicts, in geographic axes, v_i = B_coil,g(p, i) +
dB_mon(i); the reading is w_i = C_g^s v_i + noise. The rotation that fits best is the solution of
Wahba's problem, from the SVD of sum_i w_i v_i^T, and its cost is closed form, so a search over
positions alone finds the basin of the global minimum for any attitude.
"""

import numpy as np

from .frames import matrix2angles, world2body_matrix
from .model import as_components, coil_field_world
from .nlp import kernels


def wahba(b, ww, vv, rotations=True):
    """Wahba's problem for M candidates: the rotations R minimising sum_i |w_i - R v_i|^2 and
    the minimum costs, from B = sum_i w_i v_i^T (M, 3, 3), sum |w_i|^2 and sum |v_i|^2 (M,).
    Returns (rotations (M, 3, 3), or None unless ``rotations``; costs (M,)). The SVD solution,
    with the sign of the last singular vector set to keep R proper."""
    if not rotations:
        s = np.sqrt(np.maximum(_eigvalsh3(np.swapaxes(b, 1, 2) @ b), 0.0))
        det = np.linalg.det(b)
        # the smallest from det(B) = +-s1 s2 s3, exact where its eigenvalue is lost in rounding;
        # sign(det B) = det(U) det(V^T), the singular values being >= 0
        s3 = np.abs(det) / np.maximum(s[:, 0] * s[:, 1], 1e-300)
        return None, ww + vv - 2 * (s[:, 0] + s[:, 1] + np.sign(det) * s3)
    u, s, vt = np.linalg.svd(b)
    d = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    r = u @ (np.eye(3)[None] * np.stack([np.ones_like(d), np.ones_like(d), d], -1)[:, None, :]) @ vt
    return r, ww + vv - 2 * (s[:, 0] + s[:, 1] + d * s[:, 2])


def _eigvalsh3(a):
    """Eigenvalues (M, 3), largest first, of symmetric 3 x 3 matrices (M, 3, 3) in closed form
    (the trigonometric solution of the characteristic cubic): the singular values of B are the
    square roots of those of B^T B, five times faster than a batched SVD. Absolute error about
    1e-16 times the largest eigenvalue."""
    q = np.trace(a, axis1=1, axis2=2) / 3
    off = a[:, 0, 1] ** 2 + a[:, 0, 2] ** 2 + a[:, 1, 2] ** 2
    p = np.sqrt(
        np.maximum(np.einsum("mii->mi", a - q[:, None, None] * np.eye(3)) ** 2, 0).sum(1) + 2 * off
    ) / np.sqrt(6)
    safe = np.where(p > 0, p, 1.0)
    r = np.linalg.det((a - q[:, None, None] * np.eye(3)) / safe[:, None, None]) / 2
    phi = np.arccos(np.clip(r, -1.0, 1.0)) / 3
    e1 = q + 2 * p * np.cos(phi)
    e3 = q + 2 * p * np.cos(phi + 2 * np.pi / 3)
    return np.stack([e1, 3 * q - e1 - e3, e3], axis=1)


def search_start(observations, **kwargs):
    """Best starting pose (6,) m/rad of one sensor (see ``search_minima``)."""
    return search_minima(observations, **kwargs)[0][0]


DEPTH_STEPS = 5  # grid steps per depth below the coil, where that is coarser than ``step_m``
# the grid is costed on this many of the strongest samples first, and its best twentieth (at
# least GRID_KEEP points) again on all of them: the same minima, and for the 100-sensor files
# of benchmarks/bench_command.py the grid's evaluations 8.8 M -> 3.6 M (the search's 10.4 M
# -> 5.2 M)
GRID_SAMPLES, GRID_KEEP = 32, 64


def search_minima(
    observations, *, step_m=5.0, max_samples=100, depths_m=None, near=None, alternatives=2
):
    """Distinct minima of the closed-form fit, best first: a list of (pose (6,) m/rad, delta
    chi-square from the best).

    Searches a horizontal grid at depths ``depths_m`` below the mean coil height (``step_m``
    apart, or depth / DEPTH_STEPS where that is coarser), then a pattern search (``_refine``)
    from each of the best ``1 + alternatives`` distinct grid points. The grid covers the coil
    positions of the strongest readings (the field magnitude does not depend on the unknown
    attitude) plus 40 m, or, with ``near = (x, y, z, radius, z_radius)`` (a layout position and
    its uncertainty), that box. Delta chi-square uses the noise variance implied by the best fit,
    on the (up to ``max_samples``) samples searched.
    """
    coil = observations[0].coil
    mags = [np.linalg.norm(o.b_nT, axis=1) for o in observations]
    mag = np.concatenate(mags)
    spikes = np.concatenate([_spikes(m) for m in mags])
    order = np.argsort(np.where(spikes, -1.0, mag))[::-1][: int((~spikes).sum())]
    strong = order[: max_samples * 3 // 4]
    pick, few = _picked(order, max_samples), _picked(order, GRID_SAMPLES)
    # the rows searched gathered from each observations' arrays (not all of them joined first:
    # 400 sensors, a full pass each, 2 GB of copying)
    take = _rows_of(observations)
    z0 = float(np.mean(np.concatenate([o.coil_pose[:, 2] for o in observations])))

    def samples(rows):  # ``_costs``' data and keywords of the samples ``rows``
        cp = take("coil_pose", rows)
        cgb = world2body_matrix(*cp[:, 3:].T).reshape(len(rows), 9)  # (made once)
        data = (cp, take("ampere_turns", rows), take("b_nT", rows))
        return data, {"dmon": take("dmon_nT", rows), "coil": coil, "cgb": cgb}

    data, extra = samples(pick)
    if depths_m is None:
        depths_m = np.geomspace(3.0, 150.0, 16)
    if near is None:
        top = take("coil_pose", strong[: max(5, len(strong) // 10)])[:, :2]
        lo, hi = top.min(axis=0) - 40.0, top.max(axis=0) + 40.0
    else:
        x, y, z, radius, z_radius = near
        lo, hi = np.array([x, y]) - radius, np.array([x, y]) + radius
        step_m = min(step_m, max(radius / 3, 0.5))
        depths_m = z0 - np.linspace(z - z_radius, min(z + z_radius, z0 - 1.0), 7)
    # the field's pattern widens with depth: so may the grid's step (depth / DEPTH_STEPS), up
    # to a third of the layout's box
    levels = []
    for depth in np.asarray(depths_m, float):
        st = max(step_m, depth / DEPTH_STEPS)
        if near is not None:  # at least three steps across the layout's box
            st = min(st, max(near[3] / 3, 0.5))
        gx, gy = np.arange(lo[0], hi[0] + st, st), np.arange(lo[1], hi[1] + st, st)
        xy = np.array(np.meshgrid(gx, gy, indexing="ij")).reshape(2, -1).T
        levels.append(np.column_stack([xy, np.full(len(xy), z0 - depth), np.full(len(xy), st)]))
    cand, cstep = np.vstack(levels)[:, :3], np.vstack(levels)[:, 3]
    # the grid on the strongest few samples first; its best share on them all
    few_data, few_extra = samples(few)
    cost, _ = _costs(cand, *few_data, **few_extra, rotations=False)
    if len(few) < len(pick):
        best = np.argsort(cost)[: max(GRID_KEEP, len(cand) // 20)]
        cost = np.full(len(cand), np.inf)
        cost[best] = _costs(cand[best], *data, **extra, rotations=False)[0]
    seeds = []
    for j in np.argsort(cost):
        if seeds and cost[j] > 3 * max(cost[seeds[0]], 0.0) + 1e-30:
            break  # coarse fits three times worse than the best are not worth refining
        if all(np.linalg.norm(cand[j] - cand[k]) > 3 * max(cstep[j], cstep[k]) for k in seeds):
            seeds.append(j)
        if len(seeds) > alternatives:
            break
    found = []
    for j in seeds:
        pos, c = _refine(cand[j], cost[j], cstep[j], z0=z0, data=data, extra=extra)
        c, r = _costs(pos[None], *data, **extra)
        found.append((np.concatenate([pos, matrix2angles(r[0])]), c[0]))
    found.sort(key=lambda f: f[1])
    s2 = max(found[0][1], 1e-30) / max(3 * len(pick) - 6, 1)
    return [(p, (c - found[0][1]) / s2) for p, c in found]


def _rows_of(observations):
    """``take(name, rows)``: the rows ``rows`` (indices into the observations' samples one
    after another) of their field ``name``, in that order."""
    stop = np.cumsum([len(o) for o in observations])

    def take(name, rows):
        which = np.searchsorted(stop, rows, side="right")
        first = getattr(observations[0], name)
        out = np.empty((len(rows), *first.shape[1:]), first.dtype)
        for k, o in enumerate(observations):
            mine = which == k
            out[mine] = getattr(o, name)[rows[mine] - (stop[k] - len(o))]
        return out

    return take


def _picked(order, n):
    """Up to ``n`` of the samples ``order`` (strongest first): the strongest three quarters,
    the rest spread over the others."""
    strong, rest = order[: n * 3 // 4], order[n * 3 // 4 :]
    return np.concatenate([strong, rest[:: max(1, len(rest) // (n // 4 + 1))]])


_CUBE = np.array(np.meshgrid(*[np.arange(-1, 2)] * 3, indexing="ij")).reshape(3, -1).T * [1, 1, 2]


def _refine(pos, cost, step, *, z0, data, extra, levels=4, moves=4):
    """Pattern search from grid point ``pos`` (3,) of cost ``cost``: the 26 neighbours at
    half the grid ``step`` (twice that in depth), moving to the best while it improves (up to
    ``moves`` times), then at half that step, ``levels`` times: position to ``step / 16``
    as a 7 x 7 x 7 grid at each of two finer steps would give, from a sixth of the
    evaluations. Returns (position (3,), cost)."""
    h = step
    for _ in range(levels):
        h /= 2
        for _ in range(moves):
            local = pos + _CUBE * h
            local = local[local[:, 2] < z0 - 1.0]
            lc, _ = _costs(local, *data, **extra, rotations=False)
            k = int(np.argmin(lc))
            if not lc[k] < cost:
                break
            pos, cost = local[k], lc[k]
    return pos, cost


def _spikes(mag, ratio=4.0, floor=10.0):
    """(n,) true for the readings (magnitudes ``mag``, nT, in time order) more than ``ratio``
    times both neighbours' and ``floor`` times the median: a wild sample (a lost digit) that the
    strongest-first pick would take. The coil's field changes by far less from one sample to
    the next: at 3 m below a coil moving 0.4 m between samples, by a factor 1.5."""
    if mag.size < 3:
        return np.zeros(mag.size, bool)
    near = np.maximum(np.r_[mag[1], mag[:-1]], np.r_[mag[1:], mag[-2]])
    return (mag > ratio * near) & (mag > floor * np.median(mag))


def _costs(cand, coil_pose, at, w, *, dmon, coil, cgb=None, rotations=True, chunk=2000):
    """Closed-form fit cost (M,) and best rotations (M, 3, 3) (None unless ``rotations``) at
    candidate positions (M, 3); ``cgb`` as ``model_vectors`` takes it."""
    costs, rots = [], []
    n = len(w)
    for k in range(0, len(cand), chunk):
        c = cand[k : k + chunk]
        m = len(c)
        v = model_vectors(c, coil_pose, at, dmon, coil=coil, cgb=cgb).reshape(n, m * 3)
        b = (w.T @ v).reshape(3, m, 3).transpose(1, 0, 2)  # sum_i w_i v_i^T per candidate
        vv = np.einsum("nmj,nmj->m", v.reshape(n, m, 3), v.reshape(n, m, 3))
        r, cost = wahba(b, (w * w).sum(), vv, rotations)
        costs.append(cost)
        rots.append(r)
    return np.concatenate(costs), np.concatenate(rots) if rotations else None


def model_vectors(cand, coil_pose, at, dmon, *, coil, cgb=None):
    """v (n, M, 3): coil field plus monitor fluctuation, geographic axes, of each of n samples
    at each of M candidate positions: the compiled ``field`` kernel, or numpy where the kernels
    are not compiled (casadi's virtual machine is far slower than numpy's broadcasting here).
    ``cgb`` (n, 9): the samples' world-to-coil rotations, row by row, where already made."""
    n, m = len(coil_pose), len(cand)
    kern = kernels(coil)
    if kern.compiled:
        if cgb is None:
            cgb = world2body_matrix(*coil_pose[:, 3:].T).reshape(n, 9)
        block, row = np.tile(np.arange(m), n), np.repeat(np.arange(n), m)
        v = kern.run("field", cand, block, coil_pose[:, :3], cgb, at, dmon, row=row)[0]
        return v.reshape(n, m, 3)
    cp = [a[:, None] for a in as_components(coil_pose)]
    bg = coil_field_world([cand[None, :, i] for i in range(3)], cp, coil, np.asarray(at)[:, None])
    return np.stack(np.broadcast_arrays(*bg), axis=-1) + dmon[:, None, :]
