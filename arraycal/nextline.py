"""Line by line: after each survey line, solve again and say which line to sail next.

``update`` re-solves the passes so far (``rounds.solve_passes``), warm-started from the previous
update's poses (no search), every sensor the coil has passed within a depth of (``reached``: the
others wait for a line that comes close), and hands the solution to ``plan_next``, a rolling
plan. Before any line the plan is the initial design from the layout (``plan.initial_plan``,
within the plan file's budget as the two-pass loop's first day, its designs judged by the
joint bound: ``pooled``). After each line, judged within the pass being sailed
(``arraycal.liveplan``: every sensor's information that of the lines sailed, pooled on the
shared parameters and agreed with the solve; a further line adds to it in the same pass): the
design's lines left that still serve a sensor short, as designed and in its order, then the
lines of the last plan not sailed yet, less those no longer needed, moved or cut where that
does as well, and topped up with follow-up lines where they leave a sensor short, within the
area and what is left of the budget; the next line is the first of the order of least sailing
from the boat's position. Done is every sensor ``ok`` and inside the
target: the stop is the solve's, not the prediction's. Without the passes (a plan from a
solution alone) the planner treats the remaining lines as a new pass with the covariance as
every sensor's prior (``plan.remaining_plan``, ``plan.followup_plan``), on the safe side.

Units: metres, site ENU (x east, y north); headings and bearings in degrees clockwise from
north; times in seconds.
"""

import dataclasses
import time
from dataclasses import dataclass, field

import numpy as np

from .greedy import sensors_served
from .liveplan import picture, rolling_plan
from .plan import followup_plan, initial_plan, remaining_plan, sailing_order
from .rounds import solve_passes

REACH_DEPTHS = 1.0  # an update solves the sensors the coil has passed this close to (depths)


@dataclass(frozen=True)
class NextLine:
    """The line to sail next: ``start`` and ``end`` (x, y) m, its ``heading_deg`` and
    ``length_m``, the sensors it is for (``serves``), ``why`` (a sentence), and from the boat's
    last position the ``bearing_deg`` and ``distance_m`` to its start (None: position unknown);
    ``remaining_lines`` and ``remaining_s`` (coil-on, turns and transits) of the plan it
    starts, and the sensors that plan is predicted to leave short (``predicted_short``)."""

    start: tuple
    end: tuple
    heading_deg: float
    length_m: float
    serves: list
    why: str
    bearing_deg: float | None
    distance_m: float | None
    remaining_lines: int
    remaining_s: float
    predicted_short: list


@dataclass
class Update:
    """One update: the ``solution`` (a ``Solution``; None before any line), the sensors still
    short of the target (``short``: ids), ``done`` when none is, the ``next_line`` (or None,
    with ``why_none``), the ``plan`` of the remaining lines, and the seconds the solve and the
    planner took."""

    solution: object
    short: list
    done: bool
    next_line: NextLine | None
    why_none: str
    plan: object = None
    solve_s: float = 0.0
    plan_s: float = 0.0
    intended: list = field(default_factory=list)  # the plan's lines (PlanLine), next first


def bearing_deg(a, b):
    """Bearing (deg clockwise from north, [0, 360)) from point a to point b, (x, y) m."""
    return float(np.degrees(np.arctan2(b[0] - a[0], b[1] - a[1])) % 360.0)


def warm_starts(solution):
    """``solve_passes``'s ``starts`` from a previous ``Solution``: every sensor it determined
    (``ok`` or ``weak``, with a covariance), with its alternatives (None: no solution). The
    others (no data yet, unobservable, failed) are searched again: a pose the data did not
    determine is a poor place to start from."""
    if solution is None:
        return None
    return {
        s.sensor_id: [(s.pose, 0.0)] + list(s.alternatives)
        for s in solution.sensors
        if s.status in ("ok", "weak") and np.all(np.isfinite(s.pose)) and np.all(np.isfinite(s.cov))
    }


def reached(passes, layout, *, reach_depths=REACH_DEPTHS):
    """Indices of the layout's sensors that the coil has passed within ``reach_depths`` of
    their depth (horizontally, at a coil-on epoch of any of ``passes``): those an update
    solves. The coil farther away says little about a sensor (its solve is slow and its sigma
    near its prior): it waits for a line that comes close (``pending`` in live.json), and the
    final solve takes every sensor."""
    xy = [p.nav.pose[p.nav.current_A != 0] for p in passes]
    xy = np.concatenate(xy) if xy else np.zeros((0, 6))
    if not len(xy):
        return []
    coil_z = float(np.median(xy[:, 2]))
    out = []
    for k, pose in enumerate(layout.pose):
        reach = reach_depths * max(coil_z - pose[2], 1.0)
        d2 = np.square(xy[:, 0] - pose[0]) + np.square(xy[:, 1] - pose[1])
        if d2.min() <= reach * reach:
            out.append(k)
    return out


def update(
    passes,
    layout,
    *,
    settings,
    survey,
    area,
    plan_settings,
    previous=None,
    boat=None,
    spent_s=0.0,
    intended=None,
):
    """Solve ``passes`` (``Pass`` list; the last one growing) warm from ``previous`` (a
    ``Solution`` or None) with ``settings`` (``SolveSettings``), then plan the next line
    (``plan_next``: ``intended`` the lines of the last plan not sailed yet). Returns an
    ``Update``."""
    t0 = time.perf_counter()
    near = reached(passes, layout)
    sub = layout.subset(near)
    passes = [
        dataclasses.replace(p, sensors={k: v for k, v in p.sensors.items() if k in sub.ids})
        for p in passes
    ]
    solution = solve_passes(passes, settings, sub, starts=warm_starts(previous))
    solve_s = time.perf_counter() - t0
    out = plan_next(
        layout,
        solution,
        survey=survey,
        area=area,
        plan_settings=plan_settings,
        boat=boat,
        spent_s=spent_s,
        intended=intended,
        passes=passes,
    )
    out.solve_s = solve_s
    return out


def short_of_target(layout, solution, target):
    """Ids of the layout's sensors not ``ok`` and inside ``target`` (a ``Target``)."""
    by_id = {} if solution is None else solution.by_id()
    short = []
    for sid in layout.ids:
        s = by_id.get(sid)
        if s is None or s.status != "ok":
            short.append(sid)
        elif not target.meets(s.sigma_position_m, s.sigma_attitude_deg):
            short.append(sid)
    return short


def unsailed(intended, sailed, *, tolerance_m=10.0):
    """The lines of ``intended`` (``PlanLine``) that none of ``sailed`` (``PlanLine`` or
    ((x0, y0), (x1, y1))) matches: a line matches where both its ends lie within
    ``tolerance_m`` (or a tenth of its length, the larger) of the sailed line's, either way."""
    left = list(intended)
    for s in sailed:
        a, b = (np.asarray(p, float) for p in (s.xy if hasattr(s, "xy") else s))
        for ln in left:
            tol = max(tolerance_m, 0.1 * ln.length_m)
            p, q = np.asarray(ln.start, float), np.asarray(ln.end, float)
            same = max(np.hypot(*(p - a)), np.hypot(*(q - b))) <= tol
            flipped = max(np.hypot(*(p - b)), np.hypot(*(q - a))) <= tol
            if same or flipped:
                left.remove(ln)
                break
    return left


def plan_next(
    layout,
    solution,
    *,
    survey,
    area,
    plan_settings,
    boat=None,
    spent_s=0.0,
    intended=None,
    passes=None,
):
    """The next line after ``solution`` (None: before any line, from the layout alone).

    Before any line the plan is the initial design (``plan.initial_plan``). After, with the
    ``passes`` solved (``Pass`` list), the rolling plan judged within the pass
    (``liveplan.rolling_plan``: ``intended`` the lines of the last plan not sailed yet).
    Without them it is the
    cheaper (fewest sensors predicted short, then least sailing) of two, both predicted from
    the solution's covariance: the lines of the last plan not sailed yet (``intended``, pruned
    of lines no longer needed: ``plan.remaining_plan``), and, where those leave a sensor short,
    a new follow-up (``plan.followup_plan``). ``plan_settings`` (``PlanSettings``) carries the
    target and the budget: with a ``budget_s``, the lines left may take ``budget_s -
    spent_s`` (s). ``boat`` (x, y) m: where the boat is; the next line is the first of the
    plan in sailing order from there. Returns an ``Update`` (its ``plan`` the plan chosen)."""
    t0 = time.perf_counter()
    short = short_of_target(layout, solution, plan_settings.target)
    if not short:
        return Update(solution, [], True, None, "every sensor is inside the target")
    settings = plan_settings
    if settings.budget_s:
        left = settings.budget_s - spent_s
        if left <= settings.turn_s:
            why = f"the budget of {settings.budget_s:.0f} s is spent ({spent_s:.0f} s sailed)"
            return Update(solution, short, False, None, why)
        settings = dataclasses.replace(settings, budget_s=left)
    if solution is None:
        plan = initial_plan(layout, survey, area, settings=settings, pooled=True)
        source = "the initial design from the layout"
    elif passes:
        pic = picture(layout, solution, passes, survey=survey, settings=settings, short=short)
        plan = rolling_plan(pic, intended or [], survey, area=area, settings=settings, boat=boat)
        source = "the lines left, judged within the pass"
    else:
        solved = {s.sensor_id: (s.pose, s.cov, s.status) for s in solution.sensors}
        plans = []
        if intended:
            plans.append(
                (
                    remaining_plan(layout, solved, intended, survey, area=area, settings=settings),
                    "the lines left of the last plan",
                )
            )
        if not plans or plans[0][0].missing or not plans[0][0].lines:
            plans.append(
                (
                    followup_plan(layout, solved, survey, area, settings=settings),
                    "a follow-up from this solution",
                )
            )
        plans = [(p, why) for p, why in plans if p.lines] or plans[-1:]
        plan, source = min(plans, key=lambda pw: (len(pw[0].missing), pw[0].sailing_time_s))
    plan_s = time.perf_counter() - t0
    if not plan.lines:
        why = "no line inside the area helps the sensors short of the target"
        return Update(solution, short, False, None, why, plan, plan_s=plan_s)
    if plan.kind == "rolling":
        order = plan.lines
    else:
        order = sailing_order(plan.lines, start=boat)
    first = order[0]
    need = [layout.ids.index(sid) for sid in short]
    depth = survey.coil_z_m - plan.poses[:, 2]
    serves = [
        layout.ids[k] for k in sensors_served(first, need, plan.poses, depth, settings=settings)
    ]
    predicted_short = plan.missing
    by_id = {} if solution is None else solution.by_id()

    def state(sid):
        s = by_id.get(sid)
        if s is None or not np.isfinite(s.sigma_position_m):
            return f"{sid} (no sigma yet)"
        return f"{sid} ({s.sigma_position_m:.3f} m, {s.sigma_attitude_deg:.2f} deg)"

    why = (
        f"for {', '.join(state(sid) for sid in serves) or 'the sensors short of the target'}; "
        f"the first of {len(order)} line(s) ({source}) for the {len(short)} sensor(s) short of "
        f"{plan_settings.target.position_m} m / {plan_settings.target.attitude_deg} deg, "
        + (
            "predicted to bring every one inside"
            if not predicted_short
            else f"predicted to leave {len(predicted_short)} short"
        )
    )
    line = NextLine(
        start=tuple(map(float, first.start)),
        end=tuple(map(float, first.end)),
        heading_deg=bearing_deg(first.start, first.end),
        length_m=first.length_m,
        serves=serves,
        why=why,
        bearing_deg=None if boat is None else bearing_deg(boat, first.start),
        distance_m=None if boat is None else float(np.hypot(*np.subtract(first.start, boat))),
        remaining_lines=len(order),
        remaining_s=plan.sailing_time_s,
        predicted_short=predicted_short,
    )
    return Update(solution, short, False, line, "", plan, plan_s=plan_s, intended=order)
