"""Where the joint solve starts each sensor, and what it keeps of each sensor's samples: the
search's minima (``arraycal.search``), from the layout where there is one, and the samples
near enough to a sensor's start to inform it."""

import numpy as np

from .search import search_minima


def window(observations, starts, opt):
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
