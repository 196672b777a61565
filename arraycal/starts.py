"""Where the joint solve starts each sensor, and what it keeps of each sensor's samples: the
search's minima (``arraycal.search``), from the layout where there is one, and the samples
near enough to a sensor's start to inform it."""

import numpy as np

from .forks import forked_map
from .heap import Giver
from .kernels import cores_to_use, one_thread
from .nlp import DATA_FIELDS, kernels
from .prepare import memory_key
from .search import search_minima


def window(observations, starts, opt, *, consume=False):
    """Keep each sensor's samples within ``window_depths`` depths (and at least 40 m)
    horizontally of its starting position: farther, the coil field is under 10 % of its peak and
    its information (which falls as r^-8) is negligible, while it costs as much to evaluate.
    With ``consume`` the list ``observations`` is the caller's to give away: it is emptied, and
    each sensor's prepared samples go as its window is packed (``arraycal.heap``: 400 sensors,
    the peak 0.14 GB lower, the packed samples no longer made beside every prepared one)."""
    if not opt.window_depths:
        return observations
    picked, seen = [], {}
    for o in observations:
        p = starts[o.sensor_id]
        # the sensors of a pass share their coil poses (``prepare``): their columns made once
        key = memory_key(o.coil_pose)
        if key not in seen:
            c = o.coil_pose
            seen[key] = (c[:, 0].copy(), c[:, 1].copy(), float(np.mean(c[:, 2])))
        x, y, z = seen[key]
        radius = window_radius_m(z - p[2], opt)
        keep = np.hypot(x - p[0], y - p[1]) <= radius
        if keep.sum() >= 10:
            picked.append((o, keep))
    kept = {o.sensor_id for o, _ in picked}
    # a sensor whose start lies away from every sample keeps its data: the NLP decides
    rest = [o for o in observations if o.sensor_id not in kept]
    if consume:
        observations.clear()
    return _packed(picked, consume) + rest


def _packed(picked, consume=False):
    """``o.subset(keep)`` of each (observations, keep) in ``picked``, the arrays the kernels read
    (``nlp.DATA_FIELDS``) views of one array per field, their rows one after another: the
    joint solve's samples as they are (``nlp.Samples``), not copied again beside these (400
    sensors: 130 MB). With ``consume``, ``picked`` is emptied as it goes (``window``)."""
    rows = np.cumsum([0] + [int(np.count_nonzero(keep)) for _, keep in picked])
    whole = {}
    for k in DATA_FIELDS if picked else ():
        first = getattr(picked[0][0], k)
        whole[k] = np.empty((rows[-1], *first.shape[1:]), first.dtype)
    out, giver = [], Giver()
    for n, (a, b) in enumerate(zip(rows[:-1], rows[1:])):
        o, keep = picked[n]
        out.append(o.subset(keep, into={k: w[a:b] for k, w in whole.items()}))
        if consume:
            picked[n] = None
            giver.freed(o.b_nT.nbytes)
    return out


def window_radius_m(depth_m, opt):
    """Horizontal reach (m) of the samples a sensor ``depth_m`` below the coil is fitted to."""
    return max(40.0, opt.window_depths * depth_m) if opt.window_depths else np.inf


def start_poses(obs_list, sid, settings, layout):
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


def searched_starts(observations, ids, settings, layout, *, given=None):
    """``start_poses`` of each sensor of ``ids`` that ``given`` ({id: [(pose, dchi2), ...]})
    lacks: {id: [(pose, dchi2), ...]}. The searches run in forked children, one per core
    (``cores_to_use``), where the kernels are compiled (``arraycal.forks``; each child's kernel
    loop on one thread): most of a search is numpy's and Python's work between the kernel's
    calls, which threads would run one at a time."""
    given = given or {}
    mine = {sid: [] for sid in ids}
    for o in observations:
        mine[o.sensor_id].append(o)
    todo = [sid for sid in ids if not given.get(sid)]

    def one(sid):
        return start_poses(mine[sid], sid, settings, layout)

    workers = cores_to_use() if todo and kernels(mine[todo[0]][0].coil).compiled else 1
    found = dict(zip(todo, forked_map(one, todo, workers, in_child=one_thread)))
    return {sid: given.get(sid) or found[sid] for sid in ids}
