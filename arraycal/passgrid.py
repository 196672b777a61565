"""A pass on one time base, as the fluctuation stage (``arraycal.fluctuation``) sees it: every
sensor's readings interpolated to the epochs of the sensor with most samples (K, T, 3), the coil
state and coil-off windows there, where each sensor has data and its coil-off epochs clear of
spikes; the same at the windows' epochs alone (what the monitor's maps and lag are fitted to);
and results on that time base taken back to each sensor's own sample times."""

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from .backgrounds import piecewise, window_labels
from .prepare import MIN_BACKGROUND_SAMPLES, classify_coil, in_gap, spike_free
from .views import consecutive, memory_key


@dataclass
class Grid:
    """A pass on one time base: the epochs ``t`` (T,) (those of the sensor with most samples),
    the coil state and coil-off windows there, per sensor (K) its readings ``y`` (K, T, 3),
    where it has data (``have``) and its coil-off epochs clear of spikes (``offs``)."""

    ids: list
    times: dict
    t: np.ndarray
    state: np.ndarray
    windows: np.ndarray
    y: np.ndarray
    have: np.ndarray
    offs: np.ndarray


def on_one_time_base(p, tau, clocks=None):
    """The pass on one time base: its sensors with enough coil-off epochs (None: none has;
    the others are left to ``prepare``, which says what is wrong with them)."""
    ids = [s for s in p.sensors if p.sensors[s].time_s.size > 1]
    times, made = {}, {}  # made: sensors on the pass's clock sharing their times, once
    for s in ids:
        t = p.sensors[s].time_s
        c = (clocks or {}).get(s)  # an own clock: (offset, drift, reference), as prepare's
        if c is not None:
            t = t - p.sensor_lag_s
            times[s] = t + c[0] + c[1] * (t - c[2])
            continue
        if memory_key(t) not in made:
            made[memory_key(t)] = t - p.sensor_lag_s + tau
        times[s] = made[memory_key(t)]
    t = times[max(ids, key=lambda s: times[s].size)]
    state = classify_coil(p.nav, t, float(np.median(np.diff(t))))
    state[in_gap(t, p.nav.time_s)[0]] = -1
    windows = window_labels(state == 0)
    y = _stacked([_on_grid(times[s], p.sensors[s].b_nT, t) for s in ids])  # (K, T, 3)
    have = np.stack([(t >= times[s][0]) & (t <= times[s][-1]) for s in ids])
    offs = have & (windows >= 0)[None, :]
    for k in range(len(ids)):
        if offs[k].sum() >= MIN_BACKGROUND_SAMPLES:
            offs[k] = spike_free(y[k], offs[k])
    keep = offs.sum(axis=1) >= MIN_BACKGROUND_SAMPLES
    if not keep.any():
        return None
    if not keep.all():  # (a copy of y: 290 MB a pass at 400 sensors)
        ids = [s for s, k in zip(ids, keep) if k]
        times = {s: times[s] for s in ids}
        y, have, offs = y[keep], have[keep], offs[keep]
    return Grid(ids, times, t, state, windows, y, have, offs)


def at_windows(g, offs):
    """``g`` at its coil-off windows' epochs alone, with the coil-off epochs ``offs`` (K, T),
    and those epochs' indices: what the monitor's maps and lag are fitted to (an eighth of a
    pass of lines, the rest coil-on), the same numbers from smaller arrays."""
    cols = np.flatnonzero(g.windows >= 0)
    return dataclasses.replace(
        g,
        t=g.t[cols],
        state=g.state[cols],
        windows=g.windows[cols],
        y=g.y[:, cols],
        have=g.have[:, cols],
        offs=offs[:, cols],
    ), cols


def each_sensor(g, a):
    """Per sensor id, the rows (T, 3) of ``a`` (K, T, 3) at its own sample times."""
    return {s: back_to(g.t, a[k], g.times[s]) for k, s in enumerate(g.ids)}


def _stacked(parts):
    """``np.stack(parts)`` of the sensors' readings (T, 3) each, read-only: a view of the
    reader's array where they lie in it one after another (sensors logged at the same times:
    290 MB a pass at 400 sensors, not copied)."""
    rows = consecutive(parts)
    if rows is None:
        return np.stack(parts)
    y = rows.reshape(len(parts), -1, 3)
    y.flags.writeable = False
    return y


def _on_grid(t, b, grid):
    if t.size == grid.size and np.array_equal(t, grid):
        return b
    return np.stack([np.interp(grid, t, b[:, i]) for i in range(3)], axis=1)


def back_to(grid, v, t):
    """``v`` (T, 3) on the pass's epochs ``grid`` at a sensor's own times ``t``."""
    if t.size == grid.size and np.array_equal(t, grid):
        return v
    return np.stack([np.interp(t, grid, v[:, i]) for i in range(3)], axis=1)


def departures(g, level, curves):
    """(K, T, 3) the readings of ``g`` (the pass, or at its windows' epochs) less their
    backgrounds: the window means ``level`` (K, 1, 3), or the curves through their knots."""
    if curves is None:
        return g.y - level
    return g.y - np.stack([piecewise(g.t, *c) for c in curves])


class Backgrounds(Mapping):
    """Each sensor's background (T, 3) at its own sample times, by id, made when asked for
    from its knots (``backgrounds.backgrounds``' curves), with the monitor's slow part (T, 3)
    through its map where given (``fluctuation._from_monitor``): what ``fluctuation.estimate``
    found, without a (T, 3) array per sensor held from one round to the next."""

    def __init__(self, g, curves, slow=None, maps=None):
        self._t, self._times, self._curves = g.t, g.times, curves
        self._slow, self._maps, self._at = slow, maps, {}

    def __getitem__(self, sid):
        return back_to(self._t, self._made(sid, self._t, self._slow), self._times[sid])

    def _made(self, sid, t, slow):
        """Sensor ``sid``'s background at the epochs ``t``, the monitor's slow part there
        ``slow`` (or None) through its map with it."""
        bg = piecewise(t, *self._curves[sid])
        if slow is not None:
            bg += slow @ self._maps[sid].T
        return bg

    def at(self, sid, where):
        """Sensor ``sid``'s background at its samples ``where`` (a mask of its times): made
        there alone where its times are the pass's epochs (a 400-sensor pass's coil-on samples
        near a sensor are a few of its epochs)."""
        times = self._times[sid]
        if times.size != self._t.size or not np.array_equal(times, self._t):
            return self[sid][where]
        return self._made(sid, *self._where(where))

    def _where(self, where):
        """The epochs and the monitor's slow part at ``where``: every sensor's coil-on samples
        are the same epochs, so made once for them all."""
        key = (where.dtype.str, where.shape, where.tobytes())  # (a mask, or an index array)
        if key not in self._at:
            slow = None if self._slow is None else self._slow[where]
            self._at = {key: (self._t[where], slow)}  # (the last mask's alone)
        return self._at[key]

    def __contains__(self, sid):  # (Mapping's would make the background to find out)
        return sid in self._curves

    def __iter__(self):
        return iter(self._curves)

    def __len__(self):
        return len(self._curves)
