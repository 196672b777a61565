"""``arraycal watch``: follow a pass directory while its loggers write it, solve after each line,
say which line to sail next, and write ``live.json`` (and with ``serve``, show it on a page).

The loop looks at the pass's streams every ``poll_s`` (``live.PassFollower``). When a coil-on
run has ended (``live.coil_runs``: the coil-off window after it has begun) and every stream has
reached that time, it reads the pass as ``solve`` would (``live.snapshot``, cut there, so that
the next line's first samples wait for its own update), re-solves warm from the last update
and plans the next line (``nextline.update``), then writes live.json. A stream that has not
reached the line's end is waited for, and the log says where it is; a logger restart (a file
truncated or replaced) is read again from its start; a bad row is logged and waited on (the
logger may rewrite it). With ``idle_exit_s``, after that many seconds without a new row it
solves the whole pass once more, exactly as ``solve`` does (``api.solve_dirs``, cold), writes
solution.csv and solution.json, and a last live.json (``final``).
"""

import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .api import SOLVE_OUTPUTS, solve_dirs
from .errors import InputError
from .io.atomic import prepare_output_dir
from .io.livefile import live_doc, utc_now, write_live
from .io.passdir import read_layout
from .io.planfile import read_plan_config
from .live import SETTLE_S, PassFollower, check_watchable, snapshot
from .nextline import bearing_deg, plan_next, unsailed, update
from .settings import SolveSettings

POLL_S = 0.5


@dataclass
class WatchResult:
    """What a watch saw: the lines (dicts, as in live.json), every update's ``Update`` in
    order, and the final solve's ``Solution`` (None without ``idle_exit_s``)."""

    lines: list = field(default_factory=list)
    updates: list = field(default_factory=list)
    final: object = None


class _Watch:
    """The state of one watch: the follower, the lines seen, the last update, the log."""

    def __init__(self, pass_dir, out, layout_path, config, *, settings, settle_s, clock):
        self.pass_dir, self.out, self.config = pass_dir, out, config
        self.layout_path = layout_path
        self.layout = read_layout(layout_path, config.site)
        self.settings = settings
        self.clock = clock
        self.follower = PassFollower(pass_dir, settle_s=settle_s)
        self.result = WatchResult()
        self.log = []
        self.last = None  # the last Update
        self.boat = None
        self.solved_runs = 0  # runs the last solution had
        self.passes = None  # the pass as the last update solved it
        self.waiting = None  # (line, streams behind) last logged while waiting
        self.error = None  # the last bad input met, waited on
        self.warned = set()  # warnings logged

    def say(self, kind, message):
        self.log.append({"time_utc": utc_now(), "kind": kind, "message": message})

    def write(self, state, *, final=False):
        doc = live_doc(
            pass_dir=self.pass_dir,
            state=state,
            layout=self.layout,
            update=self.last,
            target=self.config.settings.target,
            lines=self.result.lines,
            boat=self.boat,
            streams=self.follower.doc(self.clock()),
            log=self.log,
            number=len(self.result.updates),
            final=final,
        )
        write_live(self.out / "live.json", doc)
        return doc

    def plan_args(self):
        return {
            "survey": self.config.survey,
            "area": self.config.area,
            "plan_settings": self.config.settings,
        }

    def start(self):
        self.last = plan_next(self.layout, None, **self.plan_args())
        self.say("update", "before any line: " + _said(self.last))
        self.write("watching")

    def step(self):
        """One look at the streams; an update where a line has ended. Returns rows gained."""
        now = self.clock()
        gained, events = self.follower.poll(now)
        for e in events:
            self.say("stream", e)
        runs = self.follower.runs()
        ended = [r for r in runs if r.ended]
        wrote = False
        if len(ended) > self.solved_runs or (self.error and gained):
            wrote = self._try_update(ended, runs, now)
        if events and not wrote:
            self.write("watching")
        return gained

    def _try_update(self, ended, runs, now):
        need = ended[-1].end_s + self.follower.settle_s
        reached = self.follower.reached()
        if reached is None or reached < need:
            behind = self.follower.behind(need, now)
            key = (len(ended), tuple(name for name, _ in behind))
            if key == self.waiting:
                return False
            self.waiting = key
            self.say(
                "waiting",
                f"line {len(ended)} ended at {ended[-1].end_s:.1f} s; waiting for "
                + "; ".join(f"{name}: {where}" for name, where in behind),
            )
            self.write("waiting")
            return True
        self.waiting = None
        later = [r.start_s for r in runs[len(ended) :]]
        until = min([reached] + [t - 1e-6 for t in later])
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                p = snapshot(self.pass_dir, until)
            except InputError as err:
                if str(err) != self.error:
                    self.error = str(err)
                    self.say("error", f"{err}; waiting for the file to change")
                    self.write("waiting")
                    return True
                return False
            self.error = None
            self.result.lines = [_line_doc(k + 1, r, p) for k, r in enumerate(ended)]
            sailed = [(ln["start_m"], ln["end_m"]) for ln in self.result.lines[self.solved_runs :]]
            self.boat = _boat(p)
            self.passes = [p]
            spent = float(p.nav.time_s[-1] - p.nav.time_s[0])
            u = update(
                [p],
                self.layout,
                settings=self.settings,
                previous=self.last.solution,
                boat=None if self.boat is None else (self.boat["x_m"], self.boat["y_m"]),
                spent_s=spent,
                intended=unsailed(self.last.intended, sailed),
                **self.plan_args(),
            )
        for message in dict.fromkeys(str(c.message) for c in caught):
            if message not in self.warned:  # each once: the same pass warns alike every line
                self.warned.add(message)
                self.say("warning", message)
        first = self.solved_runs + 1
        self.solved_runs = len(ended)
        self.last = u
        self.result.updates.append(u)
        lines = f"line {first}" if first == len(ended) else f"lines {first}-{len(ended)}"
        self.say(
            "update",
            f"{lines} solved ({len(ended)} seen; solve {u.solve_s:.1f} s, plan {u.plan_s:.1f} s, "
            f"{u.solution.return_status}): {_said(u)}",
        )
        self.write("watching")
        return True

    def finish(self):
        """The whole pass solved exactly as ``solve`` does (cold: a warm start ends at another
        point of the reweighting's 1 % tolerance, a few tenths of a sigma away); the last
        live.json."""
        cfg = self.config
        sol = solve_dirs(
            [self.pass_dir], self.out, self.layout_path, settings=self.settings, area=cfg.area
        )
        self.result.final = sol
        self.last = plan_next(
            self.layout,
            sol,
            boat=None if self.boat is None else (self.boat["x_m"], self.boat["y_m"]),
            intended=self.last.intended,
            passes=self.passes,
            **self.plan_args(),
        )
        self.say("final", "the whole pass solved as `solve` does: " + _said(self.last))
        self.write("final", final=True)


def watch_pass(
    pass_dir,
    out,
    layout_path,
    *,
    config_path=None,
    idle_exit_s=None,
    serve=None,
    poll_s=POLL_S,
    settle_s=SETTLE_S,
    on_update=None,
    stop=None,
):
    """Follow ``pass_dir`` and write ``out/live.json`` after each line (see the module
    docstring). ``layout_path`` the nominal layout.csv, ``config_path`` a plan file (target,
    budget, area, equipment). ``idle_exit_s`` (s): stop after that long without a new row and
    write the final solution; otherwise the watch runs until ``stop`` (a ``threading.Event``)
    is set or it is interrupted. ``serve`` (host, port): show the page
    (``arraycal.serve``) while watching. ``on_update(doc)`` hears of every live.json written.
    Returns a ``WatchResult``.

    The layout and the plan file are checked before ``out`` is made; ``out`` keeps live.json
    whatever ends the watch (an interrupt included)."""
    config = read_plan_config(config_path)
    read_layout(layout_path, config.site)  # checked before --out is made
    pass_dir = Path(pass_dir)
    target = config.settings.target
    settings = SolveSettings(
        target_position_m=target.position_m, target_attitude_deg=target.attitude_deg
    )
    out = prepare_output_dir(
        out,
        [p for p in (pass_dir, layout_path, config_path) if p],
        stale=("live.json",) + SOLVE_OUTPUTS,
    )
    w = _Watch(
        pass_dir,
        out,
        layout_path,
        config,
        settings=settings,
        settle_s=settle_s,
        clock=time.monotonic,
    )
    if on_update is not None:
        write = w.write

        def write_and_tell(*args, **kwargs):
            doc = write(*args, **kwargs)
            on_update(doc)
            return doc

        w.write = write_and_tell
    server = None
    if serve is not None:
        from .serve import serve_directory

        server = serve_directory(out, *serve)
    try:
        w.start()
        last_growth = time.monotonic()
        ready = False
        told = False
        while stop is None or not stop.is_set():
            ready = ready or check_watchable(pass_dir)
            if not ready and not told:  # (a mistyped PASS_DIR waits too: say for what)
                told = True
                w.say("waiting", f"no {pass_dir / 'pass.toml'} yet: waiting for it to appear")
                w.write("waiting")
            if ready and w.step():
                last_growth = time.monotonic()
            if idle_exit_s is not None and time.monotonic() - last_growth >= idle_exit_s:
                w.say("stream", f"no new row for {idle_exit_s:g} s: the pass is over")
                w.finish()
                break
            time.sleep(poll_s)
    finally:
        if server is not None:
            server.close()
    return w.result


def _said(u):
    """A sentence on an ``Update``: what is short and the next line."""
    if u.done:
        return "every sensor is inside the target: done"
    short = f"{len(u.short)} sensor(s) short ({' '.join(u.short[:8])}{' ...' * (len(u.short) > 8)})"
    if u.next_line is None:
        return f"{short}; no next line: {u.why_none}"
    n = u.next_line
    where = (
        ""
        if n.bearing_deg is None
        else f", its start {n.distance_m:.0f} m from the boat at bearing {n.bearing_deg:.0f} deg"
    )
    return (
        f"{short}; next line ({n.start[0]:.1f}, {n.start[1]:.1f}) -> ({n.end[0]:.1f}, "
        f"{n.end[1]:.1f}) m, heading {n.heading_deg:.0f} deg, {n.length_m:.0f} m{where}, "
        f"for {' '.join(n.serves) or '-'}"
    )


def _line_doc(number, run, p):
    """A line seen (a coil-on ``Run`` of pass ``p``) for live.json: its times, the coil's
    position at its first and last coil-on epochs, heading and length."""
    t, xy = p.nav.time_s, p.nav.pose[:, :2]
    a = xy[int(np.argmin(np.abs(t - run.start_s)))]
    b = xy[int(np.argmin(np.abs(t - run.end_s)))]
    return {
        "line": number,
        "start_time_s": run.start_s,
        "end_time_s": run.end_s,
        "start_m": [float(a[0]), float(a[1])],
        "end_m": [float(b[0]), float(b[1])],
        "heading_deg": bearing_deg(a, b),
        "length_m": float(np.hypot(*(b - a))),
    }


def _boat(p):
    """The boat's last position (the coil's, site ENU) in pass ``p``, for live.json."""
    if not len(p.nav.time_s):
        return None
    last = p.nav.pose[-1]
    return {
        "time_s": float(p.nav.time_s[-1]),
        "x_m": float(last[0]),
        "y_m": float(last[1]),
        "heading_deg": float(np.degrees(last[3]) % 360.0),
    }
