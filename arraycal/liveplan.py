"""The rolling plan of line by line: what the lines left should be, judged within the pass.

After a line, the planner needs each sensor's information now and what a further line adds to
it. Planned as a pass of their own with the solve's pose covariance as the prior (as a
follow-up on another day is), further lines must determine again everything else of a sensor's
block: its self-calibration, and the pass's attitude biases and clock offset, which trade with
the along-track position; that predicts the gain of one more line several times too small. But
the next line is sailed in the same pass: here every sensor's block information (20 x 20,
``arraycal.fisher``) is that of the lines sailed so far (the coil-on runs of the passes, each
taken straight from its first to its last position) at the current poses, and a further line
adds to the same block. Each block is pooled with what the other sensors' data say of the
parameters they share (``greedy.pooled_information``: the joint bound for the data so far),
and each solved sensor's pose information is raised to the solve's (``agreed``), so the
prediction now is the solve's own; where the solve is the less sure in some direction, its
sigmas over the bound (``scale``, clipped to ``SCALE_LIMITS``) say so. A further line's gain
is predicted from there, within the same block.

The plan (``rolling_plan``): while lines of the initial design are left (``designed``), those
that still pass within reach of a sensor short, as designed and in the design's order (the
two-pass loop's first day sails the same design so: line by line sails no more of it than it
needs), then greedy follow-up lines (``greedy.top_up``) where they leave a sensor short. After
the design: the lines left of the last plan, each dropped where the others do as well without
it (the longest tried first), then each replaced by the best of its ``variants`` no longer than
it (cut to the span over the sensors still short, ``trimmed``, or moved across by a quarter or
a half of their depth) where that lowers the summed target deficit, or keeps it and is shorter;
then greedy follow-up lines (the same criterion) where those leave a sensor short; then the
order to sail them from the boat (``tour``): every line and direction tried first, the rest
nearest-neighbour, the least time. Tried and not kept (benchmarks/README.md): the next line by
its deficit fall per second from the boat (it takes short lines that first reach a few
sensors), the tour improved by 2-opt, the initial design's top-up lines sailed last, the
run-in cut to one depth, the initial design within the window re-planned after each line, a
sensor not solved yet taken at the solved ones' median scale, the next line among the tours
within a turn of the least time the one that lowers the deficit most; the design's lines
pruned where the others do as well, the follow-up lines put into the design's order where
they add the least transit, the design from the layout alone (no window) sailed as designed.

Units: metres, site ENU (x east, y north); times in seconds.
"""

from dataclasses import dataclass, replace

import numpy as np

from .fisher import line_information, nominal_pose, quick_cov, sensor_prior_information
from .geometry import PlanLine, SurveyArea
from .greedy import (
    CLOSE_DEFICIT,
    pooled_information,
    sensor_information,
    sensors_served,
    target_deficit,
    top_up,
)
from .plan import sailing_order
from .results import Plan, Prediction, path_length_m, sailing_time_s

SCALE_LIMITS = (0.5, 2.0)  # a solved sensor's sigma over its predicted bound, clipped to these
DETERMINED = ("ok", "weak", "moved")  # statuses whose pose the plan takes from the solve


@dataclass
class Picture:
    """What the planner knows after a solve: ``ids``, the planning ``poses`` (K, 6), every
    sensor's block ``information`` (K, 20, 20: priors plus the lines sailed), the ``scale``
    (K, 2) of its position and attitude sigma, the sensors short of the target (``need``,
    indices; a sensor misfit in the solve is not: it needs its data fixed), and of those the
    ones that need a line within reach whatever their predicted sigma (``close``: not solved
    yet, or solved but not ``ok``)."""

    ids: list
    poses: np.ndarray
    information: np.ndarray
    scale: np.ndarray
    need: list
    close: set


def sailed_lines(passes):
    """The coil-on runs of ``passes`` (``Pass`` list), each as a straight line from the coil's
    first to its last position: [((x0, y0), (x1, y1))] in time order, pass after pass."""
    out = []
    for p in passes:
        on = np.asarray(p.nav.current_A) != 0
        edges = np.flatnonzero(np.diff(np.concatenate([[0], on.astype(int), [0]])))
        for a, b in zip(edges[::2], edges[1::2] - 1):
            if b > a:
                xy = p.nav.pose[[a, b], :2]
                out.append((tuple(map(float, xy[0])), tuple(map(float, xy[1]))))
    return out


def picture(layout, solution, passes, *, survey, settings, short):
    """The ``Picture`` after ``solution`` (a ``Solution``) of ``passes``; ``short`` the ids of
    the sensors short of the target (``nextline.short_of_target``), ``settings`` the
    ``PlanSettings``."""
    ids = list(layout.ids)
    by_id = solution.by_id()
    poses = nominal_pose(layout.pose)
    for k, sid in enumerate(ids):
        s = by_id.get(sid)
        if s is not None and s.status in DETERMINED and np.all(np.isfinite(s.pose)):
            poses[k] = s.pose
    sailed = sailed_lines(passes)
    info = line_information(sailed, ids, poses, survey, pass_name="live")
    priors = np.array([sensor_prior_information(survey, sh) for sh in layout.sigma_hz_m])
    information = agreed(pooled_information(info, priors), ids, by_id)
    bound = quick_cov(information)
    sp = np.sqrt(np.einsum("kii->k", bound[:, :3, :3]))
    sa = np.degrees(np.sqrt(np.einsum("kii->ki", bound[:, 3:, 3:])).max(axis=1))
    scale = np.ones((len(ids), 2))
    for k, sid in enumerate(ids):
        s = by_id.get(sid)
        if (
            s is not None
            and s.status in ("ok", "weak")
            and np.all(np.isfinite(s.cov))
            and np.isfinite(sp[k] * sa[k])
        ):
            ratio = np.array([s.sigma_position_m / sp[k], s.sigma_attitude_deg / sa[k]])
            scale[k] = np.clip(ratio, *SCALE_LIMITS)
    need = [
        k
        for k, sid in enumerate(ids)
        if sid in short and getattr(by_id.get(sid), "status", None) != "misfit"
    ]
    # short with its sigma inside the target (ambiguous or failed), or not solved yet: the
    # update solves a sensor only once the coil has passed close (``nextline.reached``), so
    # lines farther off that would bring its bound inside do not
    meets = target_deficit(bound, settings, scale) == 0
    unsolved = {k for k in need if getattr(by_id.get(ids[k]), "status", None) not in DETERMINED}
    close = {k for k in need if meets[k]} | unsolved
    return Picture(ids, poses, information, scale, need, close)


def designed(line):
    """Whether ``line`` (``PlanLine``) is one of the initial design's: ``plan.initial_plan``
    names them L01, L02, ... (plan.csv's track_id); the rolling plan's own lines have none."""
    return line.track_id.startswith("L")


def agreed(information, ids, by_id):
    """``information`` (K, 20, 20) with each solved sensor's pose information raised to the
    solve's (``by_id``: id -> ``SensorResult``): the pose block gains inv(solve's cov) less
    inv(the block's pose bound), its negative part left out (where the solve is the less sure,
    the block stays as it is), so the pose bound of ``quick_cov`` is the solve's own and a
    further line adds to it within the same block, with the self-calibration and the shared
    parameters as the lines so far determine them."""
    out = np.array(information, float)
    bound = quick_cov(out)
    for k, sid in enumerate(ids):
        s = by_id.get(sid)
        if s is None or s.status not in ("ok", "weak") or not np.all(np.isfinite(s.cov)):
            continue
        if not np.all(np.isfinite(bound[k])):
            continue
        try:
            gain = np.linalg.inv(s.cov) - np.linalg.inv(bound[k])
        except np.linalg.LinAlgError:
            continue
        w, v = np.linalg.eigh(0.5 * (gain + gain.T))
        out[k, :6, :6] += (v * np.maximum(w, 0.0)) @ v.T
    return out


def rolling_plan(pic, intended, survey, *, area, settings, boat=None):
    """The lines left (see the module docstring) from the ``Picture`` ``pic``: ``intended`` the
    last plan's lines not sailed yet (``PlanLine``), ``settings`` the ``PlanSettings`` (its
    budget what is left of it), ``boat`` (x, y) m or None. Returns a ``Plan`` of kind
    'rolling', its lines in sailing order from the boat, its prediction the sensors' scaled
    bound after them.

    While lines of the initial design are left (``designed``) that pass within reach of a
    sensor short, those are the plan's first lines, as designed and in the design's order
    (a design line that serves no sensor short any more is dropped); the follow-up lines
    where they leave a sensor short come after them. Then the rolling plan as above."""
    area = area or SurveyArea()
    depth = survey.coil_z_m - pic.poses[:, 2]

    def serves(ln):
        return sensors_served(ln, pic.need, pic.poses, depth, settings=settings)

    design = [ln for ln in intended if designed(ln) and serves(ln)]
    cache = {}  # each (line, sensor) pair's information, made once (``line_information``)
    if design:
        lines = design
    else:
        lines = [ln for ln in intended if serves(ln)]
        lines = _pruned(
            pic, lines, survey=survey, depth=depth, settings=settings, area=area, cache=cache
        )
    state = _state(pic, lines, survey, cache)
    extra = _topped_up(
        pic, state, lines, survey=survey, depth=depth, settings=settings, area=area, cache=cache
    )
    if extra:
        state = _state(pic, lines + extra, survey, cache)
    if design:
        order = design + tour(extra, design[-1].end, area=area, survey=survey, settings=settings)
    else:
        order = tour(lines + extra, boat, area=area, survey=survey, settings=settings)
    transits = [area.route(a.end, b.start) for a, b in zip(order[:-1], order[1:])]
    cov = quick_cov(state)
    s = np.concatenate(
        [np.repeat(pic.scale[:, :1], 3, axis=1), np.repeat(pic.scale[:, 1:], 3, axis=1)], axis=1
    )
    cov = cov * s[:, :, None] * s[:, None, :]
    prediction = Prediction(pic.ids, cov)
    return Plan("rolling", order, transits, prediction, survey, settings, pic.poses)


def _topped_up(pic, state, lines, *, survey, depth, settings, area, cache=None):
    """Greedy follow-up lines (``greedy.top_up``) where ``lines`` (information ``state``) leave
    a sensor short; [] where none is."""
    left = _short(pic, state, lines, depth=depth, settings=settings)
    if not left:
        return []
    spent = sailing_time_s(lines, 0.0, survey, settings)
    budget = settings.budget_s and max(settings.budget_s - spent, 1e-9)  # 0: none
    # a close sensor whose bound the lines bring inside needs only a line within reach;
    # one still short of it needs the information as well
    bound = target_deficit(quick_cov(state), settings, pic.scale)
    extra = top_up(
        left,
        {k for k in pic.close if k in left and bound[k] == 0},
        state,
        pic.ids,
        poses=pic.poses,
        survey=survey,
        area=area,
        settings=replace(settings, budget_s=budget),
        pass_name="live",
        scale=pic.scale,
        cache=cache,
    )
    for line in extra:
        served = sensors_served(line, pic.need, pic.poses, depth, settings=settings)
        line.purpose = " ".join(pic.ids[k] for k in served)
    return extra


def _state(pic, lines, survey, cache=None):
    """The sensors' block information (K, 20, 20) after ``lines`` too."""
    info = line_information(
        [ln.xy for ln in lines], pic.ids, pic.poses, survey, pass_name="live", cache=cache
    )
    return np.array(sensor_information(info, list(pic.information)))


def _deficit(pic, lines, *, depth, settings, state):
    """Per sensor in need: its target deficit after ``lines``; a ``close`` sensor no line
    passes within reach of counts ``CLOSE_DEFICIT`` at least."""
    need = np.array(pic.need, int)
    d = target_deficit(quick_cov(state[need]), settings, pic.scale[need])
    served = {
        k for ln in lines for k in sensors_served(ln, pic.need, pic.poses, depth, settings=settings)
    }
    close = np.array([k in pic.close and k not in served for k in need], bool)
    return np.where(close, np.maximum(d, CLOSE_DEFICIT), d)


def _short(pic, state, lines, *, depth, settings):
    d = _deficit(pic, lines, depth=depth, settings=settings, state=state)
    return [k for k, dk in zip(pic.need, d) if dk > 0]


def _pruned(pic, lines, *, survey, depth, settings, area, cache=None):
    """``lines`` less those the others do as well without (the longest tried first); then each
    replaced by the best of its variants (``variants``: cut to the sensors still short, moved
    across) no longer than it, where that lowers the summed deficit, or keeps it and is
    shorter."""
    if not lines or not pic.need:
        return []
    infos = line_information(
        [ln.xy for ln in lines], pic.ids, pic.poses, survey, pass_name="live", cache=cache
    )

    def deficit(items):
        state = np.array(sensor_information([i for _, i in items], list(pic.information)))
        return _deficit(
            pic, [ln for ln, _ in items], depth=depth, settings=settings, state=state
        ).sum()

    cur = list(zip(lines, infos))
    least = deficit(cur)
    for item in sorted(cur, key=lambda it: -it[0].length_m):
        trial = [it for it in cur if it is not item]
        if deficit(trial) <= least + 1e-9:
            cur = trial
    for j in range(len(cur)):
        line = cur[j][0]
        vs = [
            v
            for v in variants(line, pic, depth=depth, settings=settings, area=area)
            if v.length_m <= line.length_m + 1
        ]
        if not vs:
            continue
        vinfo = line_information(
            [v.xy for v in vs], pic.ids, pic.poses, survey, pass_name="live", cache=cache
        )
        best = None
        for v, info in zip(vs, vinfo):
            d = deficit(cur[:j] + [(v, info)] + cur[j + 1 :])
            better = d < least - 1e-6 or (d <= least + 1e-9 and v.length_m < line.length_m - 1.0)
            if better and (best is None or (d, v.length_m) < best[0]):
                best = ((d, v.length_m), (v, info))
        if best is not None:
            least, cur[j] = best[0][0], best[1]
    return [ln for ln, _ in cur]


def variants(line, pic, *, depth, settings, area):
    """Other lines for ``line``: cut to the sensors short it serves (``trimmed``), and moved
    across by a quarter and a half of their median depth either way (clipped to the area, the
    longest piece)."""
    served = sensors_served(line, pic.need, pic.poses, depth, settings=settings)
    if not served:
        return []
    out = [trimmed(line, pic.need, poses=pic.poses, depth=depth, settings=settings)]
    a, b = np.asarray(line.start, float), np.asarray(line.end, float)
    u = (b - a) / np.hypot(*(b - a))
    v = np.array([u[1], -u[0]])
    d = float(np.median(depth[served]))
    for off in (-0.5, -0.25, 0.25, 0.5):
        pieces = area.clip((tuple(a + off * d * v), tuple(b + off * d * v)), settings.min_line_m)
        if pieces:
            p, q = max(pieces, key=lambda pq: np.hypot(*np.subtract(pq[1], pq[0])))
            out.append(PlanLine(line.track_id, p, q, line.purpose))
    return out


def trimmed(line, need, *, poses, depth, settings):
    """``line`` cut to the span over the sensors of ``need`` it serves, with ``run_in_depths``
    of their depth either side (at least ``min_line_m``); None where it serves none."""
    served = sensors_served(line, need, poses, depth, settings=settings)
    if not served:
        return None
    a, b = np.asarray(line.start, float), np.asarray(line.end, float)
    length = float(np.hypot(*(b - a)))
    u = (b - a) / length
    along = (poses[served, :2] - a) @ u
    run = settings.run_in_depths * depth[served]
    s0, s1 = max(0.0, float((along - run).min())), min(length, float((along + run).max()))
    if s1 - s0 < settings.min_line_m:
        mid = 0.5 * (s0 + s1)
        s0, s1 = max(0.0, mid - settings.min_line_m / 2), min(length, mid + settings.min_line_m / 2)
    return PlanLine(line.track_id, tuple(a + s0 * u), tuple(a + s1 * u), line.purpose)


def tour(lines, boat, *, area, survey, settings):
    """``lines`` in the order to sail them from ``boat`` ((x, y) m or None): each line, each way,
    tried first and the rest nearest-neighbour from its end (``plan.sailing_order``); the order
    of least sailing time (transits routed), the transit from the boat included."""
    if boat is None or len(lines) < 2:
        return sailing_order(lines, start=boat)
    best, least = None, np.inf
    for j, line in enumerate(lines):
        for a, b in ((line.start, line.end), (line.end, line.start)):
            first = PlanLine(line.track_id, a, b, line.purpose)
            order = [first] + sailing_order(lines[:j] + lines[j + 1 :], start=b)
            legs = [area.route(boat, first.start)]
            legs += [area.route(p.end, q.start) for p, q in zip(order[:-1], order[1:])]
            t = sailing_time_s(order, path_length_m(legs), survey, settings)
            if t < least:
                best, least = order, t
    return best
