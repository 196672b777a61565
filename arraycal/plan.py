"""Survey design before going to sea, and the follow-up planner.

Both rank lines by the Fisher information of ``arraycal.fisher`` (the estimator's model, noise
and priors), per sensor, against the accuracy target on 1-sigma: the 3-D position sigma and the
largest attitude sigma.

Initial survey: families of parallel lines, along the array's principal axis, across it, or
both crossing. In a family, lines are placed as few as possible such that every sensor lies
within ``f`` of its depth of one (interval stabbing, exact by the greedy rule), for offsets ``f``
from a quarter to two depths; each line runs ``run_in_depths`` past the sensors it serves. Each
design is clipped to the area and its keep-out zones, timed (lines, turns, routed transits) and
scored; the design that leaves the fewest sensors missing the target, then the shortest, wins
(with a sailing-time budget, such as a weather window: the best design within it).

Follow-up: candidate lines over every sensor that misses the target (four headings, centred
and offset, two lengths), and lines through pairs of such sensors, clipped to the area. Lines
are taken greedily by the fall of the summed target deficit per second of sailing, where a
sensor's deficit is ``max(0, ln(sigma_pos / target)) + max(0, ln(sigma_att / target))``. This
is a worst-sensor criterion on purpose: D-optimal gain keeps rewarding sensors already inside
the target, while the job of a follow-up is to bring each sensor to it, and a sensor inside the
target counts nothing more. Lines stop when every sensor meets the target, no line helps, or the
budget runs out; then they are ordered for short transits.
"""

import warnings
from dataclasses import dataclass, field, replace

import numpy as np

from .data import Layout
from .errors import InputError
from .fisher import line_information, nominal_pose, predict, quick_cov, sensor_prior_information
from .geometry import PlanLine, SurveyArea
from .greedy import (
    pooled_information,
    sensor_information,
    sensors_served,
    target_deficit,
    top_up,
)
from .results import Plan, Prediction, path_length_m, sailing_time_s
from .settings import PlanSettings

TOP_UP_ROUNDS = 3  # top-ups of one design, while it leaves sensors short
TOP_UPS = 4  # initial designs short of the target that are also tried with top-up lines


@dataclass(frozen=True)
class _Scoring:
    """What every initial design is scored against: the layout, the poses planned for, each
    sensor's prior information, the survey, the area and the settings."""

    layout: Layout
    poses: np.ndarray
    priors: list
    survey: object
    area: SurveyArea
    settings: PlanSettings
    pooled: bool = False  # each sensor's information pooled on the shared parameters
    # every (line, sensor) pair's information once made (``fisher.line_information``)
    cache: dict = field(default_factory=dict)


@dataclass
class Design:
    """A scored initial design: its lines in sailing order, the transits between them, their
    information (``fisher.line_information``), the sailing time, how many sensors it leaves
    short of the target, and whether it is over the budget."""

    over_budget: bool
    missing: int
    sailing_time_s: float
    lines: list
    transits: list
    information: list


def principal_heading_deg(xy):
    """Heading (deg, clockwise from north, in [0, 180)) of the points' long axis; 0 for fewer
    than three points."""
    xy = np.asarray(xy, float)
    if len(xy) < 3:
        return 0.0
    c = np.cov((xy - xy.mean(axis=0)).T)
    w, v = np.linalg.eigh(c)
    e, n = v[:, -1]
    return float(np.degrees(np.arctan2(e, n)) % 180.0)


def initial_plan(layout, survey, area=None, *, settings=None, progress=None, pooled=False):
    """Design the first survey of ``layout`` (a ``Layout``): see the module docstring. With
    ``pooled`` each design is judged by the joint bound (each sensor's block pooled with what
    the others' data say of the shared parameters, ``greedy.pooled_information``), as the
    solve will pool them, not by each sensor's block alone (on the safe side)."""
    settings = settings or PlanSettings()
    area = area or SurveyArea()
    poses = nominal_pose(layout.pose)
    depth = survey.coil_z_m - poses[:, 2]
    t0 = principal_heading_deg(poses[:, :2])
    priors = [sensor_prior_information(survey, s) for s in layout.sigma_hz_m]
    designs = [
        (fams, kind, f)
        for fams in ((t0,), (t0 + 90,), (t0, t0 + 90))
        for kind, values in (
            ("stab", settings.offsets_depths),
            ("uniform", settings.spacings_depths),
        )
        for f in values
    ]
    scoring = _Scoring(layout, poses, priors, survey, area, settings, pooled)
    scored = []
    for i, (fams, kind, f) in enumerate(designs):
        raw = [
            ln
            for th in fams
            for ln in family_lines(poses[:, :2], depth, th, kind, value=f, settings=settings)
        ]
        lines = _clipped(raw, area, settings)
        if progress:
            progress(i + 1, len(designs) + TOP_UPS)
        if lines:
            scored.append(_score(lines, [], scoring))
    if not scored:
        raise InputError("no survey line fits inside the survey area outside its keep-out zones")
    # the cheapest designs that leave a few sensors short, topped up with lines over those
    few = max(2, len(layout.ids) // 4)
    short = sorted(
        (d for d in scored if 0 < d.missing <= few and not d.over_budget),
        key=lambda d: d.sailing_time_s,
    )
    short = short[:TOP_UPS]
    for j, d in enumerate(short):
        # again from the lines as sailed (their directions change the information a little)
        # while sensors are left short
        for _ in range(TOP_UP_ROUNDS):
            d = _topped_up(d, scoring)
            if d is None:
                break
            scored.append(d)
            if not d.missing:
                break
        if progress:
            progress(len(designs) + j + 1, len(designs) + TOP_UPS)
    # within the budget: fewest sensors short, then shortest; over it: the shortest
    best = min(
        scored,
        key=lambda d: (
            d.over_budget,
            d.sailing_time_s if d.over_budget else 0.0,
            d.missing,
            d.sailing_time_s,
        ),
    )
    if best.over_budget:
        warnings.warn(
            f"no design fits the budget of {settings.budget_s:.0f} s; the plan takes "
            f"{best.sailing_time_s:.0f} s",
            stacklevel=2,
        )
    for k, line in enumerate(best.lines):
        line.track_id = f"L{k + 1:02d}"
    prediction = predict(best.information, layout)
    plan = Plan("initial", best.lines, best.transits, prediction, survey, settings, poses)
    plan.notes = _missing_notes(plan, layout, area)
    return plan


def _topped_up(d, scoring):
    """``Design`` d with greedy lines over the sensors it leaves short, scored; None if no line
    helps or none fits the budget."""
    settings = scoring.settings
    state = _state(d.information, scoring.priors, scoring.pooled)
    need = list(np.flatnonzero(target_deficit(quick_cov(np.array(state)), settings) > 0))
    left = replace(settings, budget_s=settings.budget_s and settings.budget_s - d.sailing_time_s)
    extra = top_up(
        need,
        set(),
        state,
        scoring.layout.ids,
        poses=scoring.poses,
        survey=scoring.survey,
        area=scoring.area,
        settings=left,
        pass_name="initial",
        cache=scoring.cache,
    )
    # the greedy counts no transits: drop its last lines until the design fits the budget
    for k in range(len(extra), max(len(extra) - 4, 0), -1):
        new = _score(d.lines, extra[:k], scoring)
        if not new.over_budget:
            return new
    return None


def _score(lines, extra, scoring):
    """The ``Design`` of ``lines`` and the top-up lines ``extra``, in sailing order.

    The information is that of the lines as sailed: the direction of each (set by the sailing
    order) matters to the clock offset, which trades with the along-track position."""
    every = [PlanLine("", ln.start, ln.end, ln.purpose) for ln in lines]
    every += [PlanLine("", e.start, e.end, "initial top-up: " + e.purpose) for e in extra]
    every = sailing_order(every)
    s = scoring
    infos = line_information(
        [ln.xy for ln in every], s.layout.ids, s.poses, s.survey, pass_name="initial", cache=s.cache
    )
    settings = s.settings
    missing = int(np.sum(~_quick_meets(infos, s.priors, settings, s.pooled)))
    transits = _transits(every, s.area)
    t = sailing_time_s(every, path_length_m(transits), s.survey, settings)
    return Design(
        bool(settings.budget_s and t > settings.budget_s), missing, t, every, transits, infos
    )


def stabbing_offsets(across, half):
    """Fewest cross-track positions with every sensor k within ``half[k]`` of one (interval
    stabbing: the greedy rule on right ends is optimal)."""
    out, covered = [], np.zeros(len(across), bool)
    for k in np.argsort(across + half):
        if not covered[k]:
            c = across[k] + half[k]
            covered |= np.abs(across - c) <= half + 1e-9
            out.append(c)
    return np.array(out)


def uniform_offsets(across, spacing_m):
    """Cross-track positions ``spacing_m`` apart over the sensors' extent, centred on it."""
    n = int(np.floor((across.max() - across.min()) / spacing_m)) + 1
    mid = 0.5 * (across.max() + across.min())
    return mid + (np.arange(n) - (n - 1) / 2) * spacing_m


def family_lines(xy, depth, heading_deg, kind, *, value, settings):
    """Parallel lines at ``heading_deg`` in alternating directions (boustrophedon): ``kind``
    'stab' puts as few as possible with every sensor within ``value`` x its depth of one,
    'uniform' spaces them ``value`` x the median depth apart. Each line runs ``run_in_depths``
    past the sensors within a depth of it (lines with none are dropped)."""
    th = np.radians(heading_deg)
    u = np.array([np.sin(th), np.cos(th)])  # along the line
    v = np.array([np.cos(th), -np.sin(th)])  # across
    along, across = xy @ u, xy @ v
    if kind == "stab":
        offsets = stabbing_offsets(across, value * depth)
    else:
        offsets = uniform_offsets(across, value * float(np.median(depth)))
    lines = []
    for c in offsets:
        near = np.abs(across - c) <= np.maximum(depth, value * depth)
        if not near.any():
            continue
        run = settings.run_in_depths * depth[near]
        a0, a1 = (along[near] - run).min(), (along[near] + run).max()
        p0, p1 = a0 * u + c * v, a1 * u + c * v
        if len(lines) % 2:
            p0, p1 = p1, p0
        lines.append(PlanLine("", tuple(p0), tuple(p1)))
    return lines


def _clipped(lines, area, settings):
    out = []
    for line in lines:
        for a, b in area.clip(line.xy, settings.min_line_m):
            out.append(PlanLine(line.track_id, a, b, line.purpose))
    return out


def _transits(lines, area):
    return [area.route(a.end, b.start) for a, b in zip(lines[:-1], lines[1:])]


def _state(info, priors, pooled=False):
    """Each sensor's block information (K, 20, 20) after the lines of ``info``: its prior and
    data, with ``pooled`` what the other sensors' data say of the shared parameters too
    (``greedy.pooled_information``)."""
    if pooled:
        return pooled_information(info, priors)
    return np.array(sensor_information(info, priors))


def _quick_meets(info, priors, settings, pooled=False):
    return np.array(target_deficit(quick_cov(_state(info, priors, pooled)), settings) == 0)


def followup_plan(layout, solved, survey, area=None, *, settings=None, progress=None):
    """Lines close over the sensors an earlier solve left short of the target.

    ``solved``: {sensor id: (pose (6,) m/rad, cov (6, 6) or NaN, status)} from solution.json.
    The solve's covariance is the prior (its poses the planning positions); sensors it could not
    determine keep the layout. Returns a ``Plan`` whose prediction combines both.
    """
    settings = settings or PlanSettings()
    area = area or SurveyArea()
    ids, poses, prior_info, plan_layout, priors, before, status = _solved_priors(
        layout, solved, survey
    )
    depth = survey.coil_z_m - poses[:, 2]
    meets = before.meets(settings.target)
    # a misfit sensor needs its data or metadata fixed, not more lines
    need = [
        k
        for k, sid in enumerate(ids)
        if (not meets[k] or status[sid] != "ok") and status[sid] != "misfit"
    ]
    # a sensor the solve left ambiguous or failed needs a close line even if its sigma is small
    close = {k for k in need if meets[k]}
    state = sensor_information([], priors)
    cache = {}  # each (line, sensor) pair's information, made once (``line_information``)
    chosen = top_up(
        need,
        close,
        state,
        ids,
        poses=poses,
        survey=survey,
        area=area,
        settings=settings,
        pass_name="follow-up",
        progress=progress,
        cache=cache,
    )
    lines = sailing_order(chosen)
    infos = line_information(
        [ln.xy for ln in lines], ids, poses, survey, pass_name="follow-up", cache=cache
    )
    for k, line in enumerate(lines):
        line.track_id = f"F{k + 1:02d}"
        line.purpose = " ".join(
            ids[s] for s in sensors_served(line, need, poses, depth, settings=settings)
        )
    prediction = predict(infos, plan_layout, pose_prior_info=prior_info)
    plan = Plan(
        "follow-up", lines, _transits(lines, area), prediction, survey, settings, poses, before
    )
    plan.notes = _missing_notes(plan, layout, area) | {
        sid: "misfit in the solve: no line is planned for it; its data or the metadata (coil, "
        "navigation, monitor) must be fixed first, see its note in solution.json"
        for sid in ids
        if status[sid] == "misfit"
    }
    return plan


def _solved_priors(layout, solved, survey):
    """What a solve's result gives the planner: ids, the planning poses (the solve's where it
    determined them, else the layout's), each pose's prior information (6, 6), the layout to
    predict with, each sensor's block prior (``sensor_prior_information``), the ``Prediction``
    before any new line, and each sensor's status."""
    ids = list(layout.ids)
    poses = nominal_pose(layout.pose)
    prior_info = np.zeros((len(ids), 6, 6))
    sigma_hz = layout.sigma_hz_m.copy()
    for k, sid in enumerate(ids):
        pose, cov, status = solved.get(sid, (None, None, "missing"))
        if pose is not None and np.all(np.isfinite(pose)) and status in ("ok", "weak", "moved"):
            poses[k] = pose
        if cov is not None and np.all(np.isfinite(cov)) and status in ("ok", "weak", "moved"):
            prior_info[k] = np.linalg.inv(cov)
            sigma_hz[k] = np.nan  # the solve already holds the layout's prior
    plan_layout = Layout(ids, poses, sigma_hz, clock=layout.clock)
    priors = [sensor_prior_information(survey, s, p) for s, p in zip(sigma_hz, prior_info)]
    before = Prediction(ids, np.array([_inv_or_nan(p) for p in prior_info]))
    status = {sid: solved.get(sid, (None, None, "missing"))[2] for sid in ids}
    return ids, poses, prior_info, plan_layout, priors, before, status


def remaining_plan(layout, solved, lines, survey, *, area=None, settings=None):
    """The lines of an earlier plan not sailed yet (``lines``, ``PlanLine`` in their order),
    judged from a solve's covariance (``solved`` as ``followup_plan`` takes it): a line is
    dropped where the others leave the summed target deficit as it is (it serves no sensor
    still short; the longest tried first, by each sensor's own bound, ``quick_cov``), and where
    the lines kept leave sensors short, greedy follow-up lines over those are added (as
    ``followup_plan`` takes them, within what the budget leaves). Predicted as
    ``followup_plan`` predicts its own. Returns a ``Plan`` of kind 'remaining': the lines kept
    in their order, then those added."""
    settings = settings or PlanSettings()
    area = area or SurveyArea()
    ids, poses, prior_info, plan_layout, priors, before, status = _solved_priors(
        layout, solved, survey
    )
    cache = {}  # each (line, sensor) pair's information, made once (``line_information``)
    infos = line_information(
        [ln.xy for ln in lines], ids, poses, survey, pass_name="follow-up", cache=cache
    )

    def deficit(keep):
        cov = quick_cov(np.array(sensor_information([infos[i] for i in keep], priors)))
        return target_deficit(cov, settings)

    keep = list(range(len(lines)))
    least = deficit(keep).sum()
    for j in sorted(keep, key=lambda j: -lines[j].length_m):
        trial = [i for i in keep if i != j]
        if deficit(trial).sum() <= least + 1e-9:
            keep = trial
    kept = [lines[i] for i in keep]
    infos = [infos[i] for i in keep]
    state = sensor_information(infos, priors)
    short = np.flatnonzero(target_deficit(quick_cov(np.array(state)), settings) > 0)
    need = [int(k) for k in short if status[ids[k]] != "misfit"]
    if need:
        spent = sailing_time_s(kept, path_length_m(_transits(kept, area)), survey, settings)
        left = replace(settings, budget_s=settings.budget_s and max(settings.budget_s - spent, 0))
        extra = top_up(
            need,
            set(),
            state,
            ids,
            poses=poses,
            survey=survey,
            area=area,
            settings=left,
            pass_name="follow-up",
            cache=cache,
        )
        depth = survey.coil_z_m - poses[:, 2]
        for line in extra:
            served = sensors_served(line, need, poses, depth, settings=settings)
            line.purpose = " ".join(ids[k] for k in served)
        kept += extra
        infos += line_information(
            [ln.xy for ln in extra], ids, poses, survey, pass_name="follow-up", cache=cache
        )
    prediction = predict(infos, plan_layout, pose_prior_info=prior_info)
    plan = Plan(
        "remaining", kept, _transits(kept, area), prediction, survey, settings, poses, before
    )
    plan.notes = _missing_notes(plan, layout, area)
    return plan


def _inv_or_nan(info):
    if np.any(np.diag(info) <= 0):
        return np.full((6, 6), np.nan)
    return np.linalg.inv(info)


def sailing_order(lines, start=None):
    """The lines (``PlanLine``) in the order to sail them: nearest neighbour from the line whose
    end is farthest west-south (from ``start``, (x, y) m, where given: the boat's position),
    each line sailed in whichever direction starts nearer (new ``PlanLine`` objects; ``lines``
    are not changed)."""
    left = list(lines)
    out = []
    here = None if start is None else np.asarray(start, float)
    while left:
        if here is None:
            line = min(left, key=lambda ln: min(ln.start[0] + ln.start[1], ln.end[0] + ln.end[1]))
            flip = line.end[0] + line.end[1] < line.start[0] + line.start[1]
        else:

            def gap(ln, here=here):
                return min(np.linalg.norm(here - ln.start), np.linalg.norm(here - ln.end))

            line = min(left, key=gap)
            flip = np.linalg.norm(here - line.end) < np.linalg.norm(here - line.start)
        left.remove(line)
        a, b = (line.end, line.start) if flip else (line.start, line.end)
        out.append(PlanLine(line.track_id, a, b, line.purpose))
        here = np.asarray(b)
    return out


def _missing_notes(plan, layout, area):
    notes = {}
    sp, sa = plan.prediction.sigma_position_m, plan.prediction.sigma_attitude_deg
    for sid in plan.missing:
        k = plan.prediction.sensor_ids.index(sid)
        where = area.keep_out_of(layout.pose[k, :2])
        why = f"under keep-out zone '{where}'; " if where else ""
        if np.isfinite(sp[k]):
            notes[sid] = (
                f"{why}best predicted sigma {sp[k]:.3g} m / {sa[k]:.3g} deg misses the target "
                f"{plan.settings.target.position_m} m / {plan.settings.target.attitude_deg} deg"
            )
        else:
            notes[sid] = f"{why}no line inside the area reaches it: no prediction"
    return notes


def lawnmower(layout, survey, area, *, spacing_m, heading_deg=0.0, settings=None):
    """A plain lawnmower over the layout's extent (plus run-in): parallel lines ``spacing_m``
    apart at ``heading_deg``, alternating, clipped to the area. For comparison."""
    settings = settings or PlanSettings()
    area = area or SurveyArea()
    poses = nominal_pose(layout.pose)
    depth = survey.coil_z_m - poses[:, 2]
    th = np.radians(heading_deg)
    u, v = np.array([np.sin(th), np.cos(th)]), np.array([np.cos(th), -np.sin(th)])
    along, across = poses[:, :2] @ u, poses[:, :2] @ v
    run = settings.run_in_depths * depth.max()
    cs = np.arange(across.min(), across.max() + spacing_m / 2, spacing_m)
    cs += (across.max() - cs[-1]) / 2
    lines = []
    for i, c in enumerate(cs):
        p0, p1 = (along.min() - run) * u + c * v, (along.max() + run) * u + c * v
        lines.append(PlanLine(f"M{i + 1:02d}", *((p1, p0) if i % 2 else (p0, p1))))
    lines = _clipped(lines, area, settings)
    info = line_information([ln.xy for ln in lines], layout.ids, poses, survey, pass_name="initial")
    prediction = predict(info, layout)
    return Plan("lawnmower", lines, _transits(lines, area), prediction, survey, settings, poses)
