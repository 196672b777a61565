"""Greedy choice of lines over the sensors short of the target (the follow-up planner, and the
initial planner's top-ups): candidates, their information, and the target deficit they reduce.
See ``arraycal.plan`` for the criterion and why."""

import numpy as np

from .fisher import line_information, quick_cov, segment_distance
from .geometry import PlanLine
from .nlp import N_BLOCK, N_KEPT, N_SENSOR

UNOBSERVABLE_DEFICIT = 20.0  # deficit of a sensor with no usable information
CLOSE_DEFICIT = 0.1  # deficit of a sensor that meets the target but was ambiguous or failed


def sensor_information(info, priors):
    """Per sensor: prior plus the information of every line (20, 20)."""
    total = [p.copy() for p in priors]
    for line in info:
        for k, (_, normal) in line.items():
            total[k] += normal
    return total


def pooled_information(info, priors):
    """Each sensor's block information (K, 20, 20) after the lines of ``info``
    (``fisher.line_information``'s): its ``priors`` (K, 20, 20) and its data, plus what the
    other sensors' data say about the parameters they share (the coil's moment scale and the
    pass's attitude biases and clock offset): each other sensor's block with its own unknowns
    marginalised (with its priors), summed. For the data so far the pose bound of
    ``quick_cov`` is then the joint one's (every sensor pooled, as the solve does); a further
    line's gain to a sensor is on the safe side (the others' shares are held at what the data
    so far give them)."""
    priors = np.asarray(priors, float)
    data = np.array(sensor_information(info, list(np.zeros_like(priors))))
    sh = np.arange(N_SENSOR, N_KEPT)
    own = np.setdiff1d(np.arange(data.shape[-1]), sh)
    shares = np.zeros((len(data), sh.size, sh.size))
    for j, d in enumerate(data):
        if not np.any(d[np.ix_(sh, sh)]):
            continue
        a = (d + priors[j])[np.ix_(own, own)]
        b = d[np.ix_(own, sh)]
        try:
            m = d[np.ix_(sh, sh)] - b.T @ np.linalg.solve(a, b)
        except np.linalg.LinAlgError:
            continue
        shares[j] = 0.5 * (m + m.T)
    out = data + priors
    out[:, sh[:, None], sh[None, :]] += shares.sum(axis=0) - shares
    return out


def target_deficit(cov, settings, scale=None):
    """Target deficit (``Target.deficit``) of a pose covariance (6, 6), or of a stack
    (N, 6, 6) elementwise, against ``settings.target``; ``scale`` (2,) or (N, 2) multiplies the
    position and the attitude sigma first (a sensor's solved sigma over its predicted one)."""
    cov = np.asarray(cov, float)
    sp = np.sqrt(np.einsum("...ii->...", cov[..., :3, :3]))
    sa = np.degrees(np.sqrt(np.einsum("...ii->...i", cov[..., 3:, 3:])).max(axis=-1))
    if scale is not None:
        sp, sa = sp * scale[..., 0], sa * scale[..., 1]
    return settings.target.deficit(sp, sa, unobservable=UNOBSERVABLE_DEFICIT)


def top_up(
    need,
    close,
    state,
    ids,
    *,
    poses,
    survey,
    area,
    settings,
    pass_name,
    progress=None,
    scale=None,
    cache=None,
):
    """Greedy lines for the sensors ``need`` (indices) whose information is ``state`` (20 x 20
    each, not changed): candidates over them, taken by the fall of the summed target deficit per
    second, until none is left, no line helps, or the budget or line count runs out. A sensor in
    ``close`` needs a line within reach whatever its sigma (the solve found it ambiguous).
    ``scale`` (K, 2): each sensor's sigmas are scaled so (``target_deficit``); ``cache`` is
    ``fisher.line_information``'s. Returns the lines taken."""
    depth = survey.coil_z_m - poses[:, 2]
    cands = _candidates(need, poses, depth, area, settings=settings)
    info = line_information(
        [c.xy for c in cands], ids, poses, survey, pass_name=pass_name, cache=cache
    )
    served = [set(sensors_served(c, need, poses, depth, settings=settings)) for c in cands]
    state = np.array(state, float)
    deficit = target_deficit(quick_cov(state), settings, scale)
    deficit[list(close)] = CLOSE_DEFICIT
    cost = np.array([c.length_m / survey.speed_mps + settings.turn_s for c in cands])
    keys = [np.array(list(i), int) for i in info]
    normals = [np.array([n for _, n in i.values()]).reshape(-1, N_BLOCK, N_BLOCK) for i in info]
    near = [np.array([kk in served[i] for kk in keys[i]], bool) for i in range(len(cands))]
    post = [np.zeros(k.size) for k in keys]  # each candidate's sensors' deficits were it sailed
    gain = np.zeros(len(cands))
    holding = [[] for _ in state]  # each sensor's candidates
    for i, k in enumerate(keys):
        for kk in k:
            holding[kk].append(i)
    is_close = np.zeros(len(state), bool)
    is_close[list(close)] = True

    def update(parts):
        """Each (candidate, mask of its sensors) of ``parts``: those sensors' deficits were it
        sailed into ``post``, and the candidate's gain, in batches of about BATCH sensors (a
        400-sensor plan's first had 100 thousand, each batch's arrays 20 x 20 a sensor). A
        choice changes the deficits of its own sensors alone: only they are made again."""
        batch, size = [], 0
        for i, m in parts:
            if m.any():
                batch.append((i, m))
                size += int(m.sum())
            if size >= BATCH:
                one_batch(batch)
                batch, size = [], 0
        if batch:
            one_batch(batch)

    def one_batch(parts):
        flat = np.concatenate([keys[i][m] for i, m in parts])
        d = target_deficit(
            quick_cov(state[flat] + np.concatenate([normals[i][m] for i, m in parts])),
            settings,
            None if scale is None else scale[flat],
        )
        pending = is_close[flat]
        near_flat = np.concatenate([near[i][m] for i, m in parts])
        d = np.where(pending, np.where(near_flat, 0.0, deficit[flat]), d)
        for (i, m), di in zip(parts, np.split(d, np.cumsum([m.sum() for _, m in parts])[:-1])):
            post[i][m] = di
            gain[i] = (deficit[keys[i]] - post[i]).sum() / cost[i]

    update([(i, np.ones(k.size, bool)) for i, k in enumerate(keys)])
    chosen, spent = [], 0.0
    while cands and deficit.sum() > 0 and len(chosen) < settings.max_followup_lines:
        rate = np.where((settings.budget_s or np.inf) >= spent + cost, gain, -np.inf)
        rate[chosen] = -np.inf
        best = _first_best(rate)
        if not rate[best] > 0:
            break
        chosen.append(best)
        spent += cost[best]
        k = keys[best]
        deficit[k] = post[best]
        state[k] += normals[best]
        is_close[k[deficit[k] == 0]] = False
        touched = np.zeros(len(state), bool)
        touched[k] = True
        update([(i, touched[keys[i]]) for i in sorted({i for kk in k for i in holding[kk]})])
        if progress:
            progress(len(chosen), None)
    return [cands[i] for i in chosen]


BATCH = 4096  # sensors' deficits made at once (``top_up``)
TIE = 1e-9  # rates of deficit fall this close (relative) are the same (``_first_best``)


def _first_best(rate):
    """The first of the candidates whose ``rate`` is the largest within TIE: candidates that
    tie (a close sensor's deficit taken off by any line within reach, lines of the same length)
    differ only in the last digits of the poses they were made from, which differ from one
    machine's arithmetic to another's; the first, in the candidates' own order, is the same on
    every machine."""
    top = np.max(rate)
    if not np.isfinite(top):
        return int(np.argmax(rate))
    return int(np.flatnonzero(rate >= top - TIE * abs(top))[0])


def _candidates(need, poses, depth, area, *, settings):
    """Lines over each sensor in need at four headings, centred and offset to either side, and
    through each close pair of them; clipped, and kept where they still pass close."""
    raw = []
    for k in need:
        d = depth[k]
        for th in np.radians([0.0, 45.0, 90.0, 135.0]):
            u, v = np.array([np.sin(th), np.cos(th)]), np.array([np.cos(th), -np.sin(th)])
            for off in (0.0, settings.followup_offset_depths, -settings.followup_offset_depths):
                for run in (1.0, settings.run_in_depths):
                    c, half = poses[k, :2] + off * d * v, max(run * d, settings.min_line_m)
                    raw.append((k, (tuple(c - half * u), tuple(c + half * u))))
    for a in need:  # through each sensor in need and its nearest two others
        others = [b for b in need if b != a]
        gaps = np.linalg.norm(poses[others, :2] - poses[a, :2], axis=1) if others else []
        for j in np.argsort(gaps)[:2]:
            b = others[j]
            pa, pb = poses[a, :2], poses[b, :2]
            if a < b and 1.0 < gaps[j] < 3.0 * max(depth[a], depth[b]):
                u = (pb - pa) / gaps[j]
                raw.append(
                    (
                        a,
                        (
                            tuple(pa - settings.run_in_depths * depth[a] * u),
                            tuple(pb + settings.run_in_depths * depth[b] * u),
                        ),
                    )
                )
    out = []
    for k, line in raw:
        for a, b in area.clip(line, settings.min_line_m):
            cand = PlanLine("", a, b, "follow-up")
            if (
                segment_distance(cand.xy, poses[k : k + 1, :2])[0]
                <= settings.followup_reach_depths * depth[k]
            ):
                out.append(cand)
    return out


def sensors_served(line, need, poses, depth, *, settings):
    """Those of the sensors ``need`` that ``line`` passes within reach of."""
    need = np.asarray(need, int)
    if not need.size:
        return []
    dist = segment_distance(line.xy, poses[need, :2])
    return [int(k) for k in need[dist <= settings.followup_reach_depths * depth[need]]]
