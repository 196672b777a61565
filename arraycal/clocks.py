"""Sensors on clocks of their own: what the estimator reports of each own clock and says of
its sensors, and what ``arraycal.api.solve_passes`` applies by interpolating anew.

The unknowns and the model are ``arraycal.nlp``'s and ``arraycal.problem``'s: per own clock and
pass an offset (s) and a drift, navigation time = t + offset + drift (t - t_ref) for the
sensor's lag-corrected time t.
"""

import dataclasses
from dataclasses import replace

import numpy as np

from .results import ClockParameters

CLOCK_ROUNDS = 12  # solves at most where own clocks are declared (``solve_passes``)
# the part of an own clock's estimate applied while it is fitted to the monitor too: to first
# order a fluctuation new every sample interval overstates a misalignment of a third of it by
# some 40 %, and applied whole the estimates overshoot and swing (realism24: 70, -29, 10 ms)
FINE_STEP = 0.7
CLOCK_WORDS = ("offset", "drift")  # an own clock's two unknowns, as notes name them


def clock_parameters(problem, offset_entry, drift_entry):
    """``ClockParameters`` of each of ``problem.clocks``; ``offset_entry(i)`` and
    ``drift_entry(i)`` give the ``SharedParameter`` of unknown i in s and in ppm."""
    unk, out = problem.unknowns, []
    for c, clock in enumerate(problem.clocks):
        idx = unk.clock(c)
        mine = [b for b in problem.blocks if b.clock == c]
        span = max(float(np.abs(b.obs.time_s - clock.t_ref).max()) for b in mine)
        out.append(
            ClockParameters(
                clock.name,
                unk.pass_names[clock.pass_index],
                clock.sensors,
                clock.t_ref,
                span,
                offset_entry(idx[0]),
                drift_entry(idx[1]),
            )
        )
    return out


def clock_at_bound(problem, i):
    """(words, sensor indices) of own clock unknown ``i`` held at its bound; None where ``i``
    is not an own clock's."""
    unk = problem.unknowns
    c = next((c for c in range(len(unk.clocks)) if i in unk.clock(c)), None)
    if c is None:
        return None
    clock = problem.clocks[c]
    what = (
        f"the {CLOCK_WORDS[list(unk.clock(c)).index(i)]} of clock {clock.name} in pass "
        f"{unk.pass_names[clock.pass_index]}"
    )
    return what, sorted({b.sensor for b in problem.blocks if b.clock == c})


def unsplit(clocks):
    """``ClockParameters`` of a solve with one pose per pass for sensors that moved (their ids
    ``id@pass``) with their sensors' ids as they are."""
    return [
        replace(c, sensors=tuple(dict.fromkeys(s.partition("@")[0] for s in c.sensors)))
        for c in clocks
    ]


CONFOUNDED = 2.0  # a position sigma this many times its sigma were the clock known


def clock_notes(results, clocks, post):
    """Results of sensors on an own clock with a note where the data did not separate the clock
    from the sensor's position along the lines: its position sigma more than ``CONFOUNDED``
    times what it would be were the clock known, or the clock's offset left to its prior in some
    pass (lines over it in one direction only, at one speed, and a smooth coil). The sigma is
    honest (the clock is marginalised), so the status already says how well it is placed."""
    loose = {}
    for c in clocks:
        if c.offset.estimated and not c.offset.determined:
            for sid in c.sensors:
                loose.setdefault(sid, []).append(c)
    out = []
    for k, r in enumerate(results):
        notes = []
        given = post.given_clock.get(k)
        if given is not None and np.all(np.isfinite(r.cov)):
            known = float(np.sqrt(np.trace(given[:3, :3])))
            if r.sigma_position_m > CONFOUNDED * known:
                notes.append(
                    f"its position and its own clock are not separated by the data (sigma "
                    f"{r.sigma_position_m:.3g} m, {known:.3g} m were its clock known)"
                )
        for c in loose.get(r.sensor_id, []):
            notes.append(
                f"its own clock ({c.clock}) is not determined in pass {c.pass_name} (sigma "
                f"{c.offset.sigma:.3g} s, prior {c.offset.prior_sigma:.3g} s)"
            )
        if notes:
            note = "; ".join(notes) + (
                ": lines over it in both directions, or at changing speed, would separate them"
            )
            r = replace(r, note=f"{r.note}; {note}" if r.note else note)
        out.append(r)
    return out


def sensor_clocks(passes, layout, applied):
    """``prepare``'s sensor_clocks: for every sensor the layout puts on an own clock, in every
    pass, its clock's (offset, drift, reference) applied so far (``applied``: {(clock, pass):
    (offset, drift, reference)}; none yet: zeros)."""
    if layout is None or layout.clock is None:
        return None
    return {
        (p.name, sid): applied.get((clock, p.name), (0.0, 0.0, 0.0))
        for p in passes
        for sid, clock in zip(layout.ids, layout.clock)
        if clock is not None
    }


def clock_moves(c, fine=False):
    """Whether an own clock's estimate (``ClockParameters``) moves its samples by over 10 ms
    (1 ms where ``fine``: fitted to the monitor's fluctuation too), significantly (its offset or
    drift beyond 3 sigma: a clock its data leave to the prior is not chased by
    re-interpolation)."""
    if not c.offset.estimated:
        return False
    parts = [c.offset] + ([c.drift] if c.drift.estimated else [])
    shift = abs(c.offset.value) + (abs(1e-6 * c.drift.value) * c.span_s if c.drift.estimated else 0)
    return shift >= (0.001 if fine else 0.01) and any(abs(p.value) > 3 * p.sigma for p in parts)


def clock_total(c, applied):
    """``ClockParameters`` ``c`` with what re-interpolation applied added: offset and drift in
    total, at the first round's reference time."""
    if (c.clock, c.pass_name) not in applied or not c.offset.estimated:
        return c
    a, d, ref = applied[(c.clock, c.pass_name)]
    drift = c.drift
    if drift.estimated:
        drift = dataclasses.replace(
            drift,
            value=1e6 * d + drift.value * (1 + d),
            applied_by_reinterpolation=1e6 * d,
        )
    return dataclasses.replace(
        c,
        reference_time_s=ref,
        offset=dataclasses.replace(
            c.offset, value=c.offset.value + a, applied_by_reinterpolation=a
        ),
        drift=drift,
    )
