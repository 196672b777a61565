"""From passes to a solution, in rounds: what one solve finds makes the next one's data better.

A round prepares the passes (``arraycal.prepare``) with each pass's backgrounds and fluctuation
(``arraycal.fluctuation``) and solves them jointly (``arraycal.estimate``). Another round follows,
warm-started from the last one's poses (no search), where the last one's answer changes the
data the solver fits:

- a pass's clock offset is over 10 ms: the NLP applies it to first order (navigation rates times
  tau), so navigation and monitor are interpolated anew at the corrected times;
- a pass has no monitor: the first round has only the sensors' coil-off epochs to watch the
  fluctuation; with poses, every sensor away from the coil watches it all the time: two more
  rounds at least, then more until no pose moves between two by a NEES of SETTLED, at most
  ARRAY_ROUNDS in all (a fixed point that a clustered array approaches slowly); a sensor still
  moving then is ``weak``, saying so;
- the monitor's transfer, once the attitudes are known, departs from the one the fluctuation
  applies (the prior's at first: a gain away from 1, a monitor that records what the array does
  not see): read off the sensors' maps of the monitor and their attitudes
  (``fluctuation.with_attitudes``, cheap), the monitor's record then goes through it
  (``fluctuation.through``); only where the maps cannot be read, the monitor misfits, or the
  pass has sensors on their own clocks, from every sensor at every epoch with the coil model
  taken off.
"""

import dataclasses
import functools
import warnings

import numpy as np

from . import fluctuation
from .clocks import CLOCK_ROUNDS, FINE_STEP, clock_moves, clock_total, sensor_clocks
from .estimate import solve
from .prepare import by_line, prepare
from .results import SensorResult

MAX_ROUNDS = 4
# with a pass that has no monitor: rounds at most, and the largest change of a pose between two
# rounds (its NEES against the last covariance) at which the array's fluctuation has settled
ARRAY_ROUNDS = 8
SETTLED = 0.1


def solve_passes(
    passes, settings=None, layout=None, *, rounds=MAX_ROUNDS, progress=None, starts=None
):
    """Prepare and solve ``passes`` (a list of ``Pass``) in rounds (see the module docstring);
    ``settings`` a ``SolveSettings``, ``layout`` the nominal ``Layout`` (with the sensors on
    clocks of their own). ``starts`` (as ``estimate.solve`` takes them: {sensor id: [(pose,
    dchi2), ...]}, a previous solution's) warm-starts the first round: no search, the sensors
    it lacks searched as usual. Returns the last round's ``Solution``: the clock offsets reported in
    its ``passes`` and ``clocks`` are the totals, each pass carries its ``fluctuation`` and
    each sensor its ``backgrounds``.

    Own clocks (``arraycal.clocks``) are re-interpolated like a pass's offset, in up to
    ``CLOCK_ROUNDS`` rounds: found from the coil's field until they move their samples by less
    than 10 ms, then fitted to the monitor's fluctuation too (``fine``) down to 1 ms, applied
    at ``FINE_STEP`` of their estimate (applied whole they overshot)."""
    use_fl = settings is None or settings.effective().fluctuation
    offsets = {p.name: 0.0 for p in passes}
    clocks = {}  # (clock, pass) -> (offset s, drift, reference s) applied by re-interpolation
    fine = False
    if layout is not None and getattr(layout, "clock", None) is not None and any(layout.clock):
        rounds = max(rounds, CLOCK_ROUNDS)
    unmonitored = use_fl and any(p.monitor is None for p in passes)
    if unmonitored:
        rounds = max(rounds, ARRAY_ROUNDS)
    fl, array_rounds, seen, lags, before, warm = None, 0, None, {}, None, False
    moving = []
    for last in range(rounds):
        own = sensor_clocks(passes, layout, clocks)
        if use_fl and fl is None:
            fl = plain = _fluctuations(passes, offsets, own, lags=lags)  # plain: with no pose
        observed = functools.partial(_observed, passes, offsets=offsets, fl=fl, own=own, warm=warm)
        observations = observed()
        walks = any(o.background_extra_nT > 0 for o in observations)
        handed = _once(observations, observed)
        del observations  # the solve alone holds them (``estimate.solve``)
        sol = solve(
            handed,
            settings,
            layout,
            progress,
            starts=starts,
            clock_reference={key: ref + a for key, (a, _, ref) in clocks.items()},
            monitor=fine,
        )
        taus = {p.pass_name: p.time_offset for p in sol.passes}
        clock = any(t.estimated and abs(t.value) >= 0.01 for t in taus.values())
        moved_clocks = [c for c in sol.clocks if clock_moves(c, fine)]
        if last == rounds - 1 or not sol.converged:
            moving = _unsettled(sol, before) if unmonitored and sol.converged else []
            break
        again = clock or bool(moved_clocks) or (walks and not warm)
        if not clock and not moved_clocks and sol.clocks and not fine:
            if any(p.monitor is not None for p in passes):
                fine = again = True  # own clocks: the monitor's fluctuation fits them too
        ahead = {n: offsets[n] + (t.value if t.estimated and clock else 0) for n, t in taus.items()}
        ahead_clocks = dict(clocks)
        step = FINE_STEP if fine else 1.0
        for c in moved_clocks:
            a, d, ref = clocks.get((c.clock, c.pass_name), (0.0, 0.0, c.reference_time_s))
            ahead_clocks[(c.clock, c.pass_name)] = (
                a + step * c.offset.value,
                d + step * 1e-6 * c.drift.value * (1 + d),
                ref,
            )
        if use_fl:
            poses = {s.sensor_id: s for s in sol.sensors if np.all(np.isfinite(s.pose))}
            owned = {p.name for p in passes if any((p.name, s) in (own or {}) for s in p.sensors)}
            quick = _read_off(passes, plain, poses, owned)
            if not again and all(quick.values()):
                seen = quick  # the transfer from the maps and the attitudes: another round?
                if not any(_transfer_departs(quick[p.name], p, fl[p.name]) for p in passes):
                    break
            times = (ahead, sensor_clocks(passes, layout, ahead_clocks))
            if (clock or moved_clocks) and len(owned) < len(passes):  # the maps at new times
                plain = _fluctuations([p for p in passes if p.name not in owned], *times, lags=lags)
                quick = _read_off(passes, plain, poses, owned)
            read = [p.name for p in passes if _reads_off_maps(p, quick.get(p.name))]
            new = {n: fluctuation.through(plain[n], quick[n].transfer) for n in read}
            rest = [p for p in passes if p.name not in new]
            new.update(_fluctuations(rest, *times, poses=poses, lags=lags) if rest else {})
            moving = _unsettled(sol, before) if unmonitored else []
            if unmonitored and (array_rounds < 2 or moving):
                array_rounds += 1
                again = True
            before = sol
            again |= any(_transfer_departs(new[p.name], p, fl[p.name]) for p in passes)
            fl = new if again else fl
            seen = new
        if not again:
            break
        offsets, clocks = ahead, ahead_clocks
        starts = {s.sensor_id: [(s.pose, 0.0)] + list(s.alternatives) for s in sol.sensors}
        warm = True
    sol.passes = [
        dataclasses.replace(
            p,
            time_offset=dataclasses.replace(
                p.time_offset,
                value=p.time_offset.value + offsets[p.pass_name],
                applied_by_reinterpolation=offsets[p.pass_name],
            ),
        )
        if p.time_offset.estimated
        else p
        for p in sol.passes
    ]
    sol.clocks = [clock_total(c, clocks) for c in sol.clocks]
    if use_fl:
        # the transfer as the last poses see it, with the backgrounds the last round used
        sol = _with_fluctuation(
            sol,
            {
                n: dataclasses.replace(pf, transfer=seen[n].transfer) if seen and n in seen else pf
                for n, pf in fl.items()
            },
        )
        _unsettled_weak(moving, rounds)
    return _with_dead_sensors(sol, passes)


def _observed(passes, *, offsets, fl, own, warm):
    """A round's observations: the passes prepared at its clock offsets and fluctuations, in
    a later round each cut into its lines (``by_line``: cold, the lines' errors made IPOPT
    crawl a valley)."""
    observations = prepare(passes, time_offsets=offsets, fluctuations=fl, sensor_clocks=own)
    return by_line(observations) if warm else observations


def _once(observations, again):
    """A function that returns ``observations`` the first time, forgetting them (so the solve
    alone holds them, ``estimate.solve``), and ``again()`` after."""
    held = [observations]
    return lambda: held.pop() if held else again()


def _unsettled_weak(moving, rounds):
    """Sensors whose pose still moved in the last round without a monitor are ``weak``, saying
    why: the array's own fluctuation, estimated from the poses, had not settled."""
    for s in moving:
        if s.status == "ok":
            s.status = "weak"
            s.note = (
                f"no monitor: the array's own fluctuation had not settled after {rounds} rounds "
                "(this sensor's pose still moved): its sigma may be too small"
            )


def _unsettled(sol, before):
    """The sensors (results of ``sol``) whose pose moved from the round that found ``before``
    by more than SETTLED (its NEES against its covariance); all where there was none."""
    if before is None:
        return list(sol.sensors)
    was = {s.sensor_id: s.pose for s in before.sensors}
    out = []
    for s in sol.sensors:
        if s.sensor_id in was and np.all(np.isfinite(s.cov)) and np.all(np.isfinite(s.pose)):
            d = s.pose - was[s.sensor_id]
            d[3:] = (d[3:] + np.pi) % (2 * np.pi) - np.pi
            if float(d @ np.linalg.lstsq(s.cov, d, rcond=None)[0]) > SETTLED:
                out.append(s)
    return out


def _fluctuations(passes, offsets, own, *, poses=None, lags=None):
    """Each pass's ``PassFluctuation`` at its clock offset, own clocks at theirs; ``lags`` a
    dict of the monitors' lags found so far, by pass and times (read and filled in)."""
    out = {}
    lags = {} if lags is None else lags
    for p in passes:
        clk = {sid: v for (name, sid), v in (own or {}).items() if name == p.name}
        key = (p.name, offsets[p.name], tuple(sorted(clk.items())))
        pf = fluctuation.estimate(
            p,
            tau=offsets[p.name],
            poses=poses,
            clocks=clk,
            lag=lags.get(key),
        )
        if pf.transfer is not None:
            lags[key] = (pf.transfer.lag_s, pf.transfer.lag_sigma_s)
        out[p.name] = pf
    return out


def _read_off(passes, plain, poses, owned):
    """Per pass, the transfer read off the maps of ``plain`` (its fluctuation with no pose) at
    the ``poses`` (``fluctuation.with_attitudes``); None for the passes ``owned`` (with sensors
    on their own clocks: see ``_reads_off_maps``)."""
    return {
        p.name: None
        if p.name in owned or p.name not in plain
        else fluctuation.with_attitudes(plain[p.name], poses)
        for p in passes
    }


def _reads_off_maps(p, quick):
    """Whether pass ``p``'s fluctuation can go through the transfer read off the maps
    (``quick``, from the coil-off departures from the windows' means, ``with_attitudes``): it
    has a monitor, enough sensors' maps, and the monitor records nothing the array does not see
    (misfit within twice its noise); else it is estimated from every sensor at every epoch
    with the poses (whose fit of the transfer took a walking background between the windows
    for fluctuation: on realism24 a gain 0.9 % off at 17 sigma where the monitor was true).
    Passes with sensors on their own clocks are left to the poses (the caller gives no
    ``quick``): a map fitted at a clock still off shrinks by that sensor's error, and through
    their mean the own clocks' sigmas came out too small (realism24 NEES 7.8, 4 sensors outside
    3 sigma)."""
    if p.monitor is None or quick is None or quick.transfer.matrix is None:
        return False
    misfit = quick.transfer.misfit_nT
    return bool(np.isfinite(misfit) and misfit <= 2 * p.noise.monitor_nT)


def _transfer_departs(pf, p, current):
    """Whether the transfer ``pf`` found departs from the one the fluctuation ``current``
    applies (its gain, or the prior's where it has none): a gain more than 3 sigma and 1 %
    away, or a monitor misfit over twice its noise where ``current`` was read off the maps
    (one with the poses weighs the monitor by its misfit already)."""
    t = pf.transfer
    if t is None or p.monitor is None:
        return False
    was = current.transfer.gain if current.transfer is not None else t.prior.gain
    was = np.where(np.isfinite(was), was, t.prior.gain)
    away = np.abs(t.gain - was)
    gain = bool(np.any((away > 3 * t.gain_sigma) & (away > 0.01 * was)))
    misfit = bool(np.isfinite(t.misfit_nT) and t.misfit_nT > 2 * p.noise.monitor_nT)
    return gain or (misfit and bool(current.maps))


def _with_fluctuation(sol, fl):
    """Each pass's fluctuation on its ``PassParameters``, each sensor's drift on its result; a
    sensor whose background the windows cannot follow is ``misfit``, saying so."""
    for name, pf in fl.items():
        if pf.note:
            warnings.warn(f"pass {name}: {pf.note}", stacklevel=3)
        t = pf.transfer
        if t is not None and np.any(np.abs(t.gain - t.prior.gain) > 3 * t.prior.gain_sigma):
            warnings.warn(
                f"pass {name}: the monitor records the fluctuation "
                f"{', '.join(f'{g:.1f}' for g in t.gain)} times the array's (prior "
                f"{t.prior.gain:g} +- {t.prior.gain_sigma:g}): its units or its station wrong?",
                stacklevel=3,
            )
    sol.passes = [dataclasses.replace(p, fluctuation=fl.get(p.pass_name)) for p in sol.passes]
    for s in sol.sensors:
        s.backgrounds = [
            (name, pf.drift[s.sensor_id])
            for name, pf in fl.items()
            if s.sensor_id in pf.drift and name in s.passes
        ]
        bad = [(n, d) for n, d in s.backgrounds if not d.followable]
        if bad and s.status in ("ok", "weak"):
            n, d = bad[0]
            s.status = "misfit"
            s.note = (
                f"pass {n}: its background moves {d.bridge_nT:.2g} nT between coil-off windows, "
                f"more than its noise ({s.noise_nT:.2g} nT): lines too long for the windows "
                "to follow it"
            )
    return sol


def _with_dead_sensors(sol, passes):
    """Sensors left out as dead channels in every pass become ``failed`` rows that say why."""
    found = {s.sensor_id for s in sol.sensors if s.samples > 0}
    dead = {}
    for p in passes:
        for sid, why in p.dead.items():
            if sid not in found:
                dead.setdefault(sid, why)
    if dead:
        warnings.warn(f"dead sensor(s) left out: {'; '.join(dead.values())}", stacklevel=3)
    keep = [s for s in sol.sensors if s.sensor_id not in dead]
    nan6 = np.full((6, 6), np.nan)
    for sid, why in dead.items():
        keep.append(SensorResult(sid, np.full(6, np.nan), nan6, status="failed", note=why))
    sol.sensors = keep
    return sol
