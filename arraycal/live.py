"""Following a pass directory while its loggers write it (``arraycal watch``).

Loggers append rows to nav.csv, sensors.csv and monitor.csv. ``Tail`` follows one such file: the
rows it gains since the last look, a last row still being written waited for (not refused), a
file truncated or replaced (a logger restarted) read again from its start. ``PassFollower``
follows the three streams of a pass directory and says what it saw (restarts, a stream that
stalls while the others go on). ``coil_runs`` finds the coil-on runs (survey lines) in the
navigation's current and which of them have ended (the coil-off window after it has begun).
``snapshot`` reads the pass as ``arraycal solve`` does (the contract's readers, with their
checks) and cuts every stream at one time.

Times are the pass's ``time_s`` (s); wall-clock times, where a stall is measured, are
``time.monotonic`` seconds.
"""

import csv
import dataclasses
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .data import Nav, Series
from .errors import InputError
from .io.passdir import read_pass
from .io.tomlfile import read_toml

STREAMS = ("nav.csv", "sensors.csv", "monitor.csv")
SETTLE_S = 5.0  # coil off this long (pass time) after a run: the run has ended
HEAD_BYTES = 512  # the start of a file, compared at every look to see it was not rewritten


class Tail:
    """One growing CSV file of the contract (``#`` comments, a header row, data rows).

    ``poll()`` reads the bytes the file gained: complete rows are counted, and the values of
    ``columns`` (floats) kept (``keep``: every row's, else the last row's only); bytes after the
    last line end (a row being written) wait for the next look. A file that shrank, was
    replaced by another (a new inode) or whose first bytes changed is a restarted logger: it is
    read again from its start (``restarts`` counts them). A row whose cells are not numbers
    is counted in ``bad_rows`` and left to the contract's reader (``snapshot``) to name."""

    def __init__(self, path, columns=("time_s",), *, keep=False):
        self.path = Path(path)
        self.columns = tuple(columns)
        self.keep = keep
        self.restarts = 0
        self._reset()

    def _reset(self):
        self.ident = None  # (device, inode) of the file read
        self.offset = 0  # bytes read, the pending ones included
        self.head = b""  # the file's first HEAD_BYTES bytes as read
        self.pending = b""  # bytes after the last line end
        self.header = None
        self.index = {}
        self.rows = 0
        self.bad_rows = 0
        self.values = {c: [] for c in self.columns}

    @property
    def exists(self):
        return self.ident is not None

    @property
    def partial(self):
        """Whether a row is being written (bytes after the last line end)."""
        return bool(self.pending.strip())

    def last(self, column="time_s"):
        """The last complete row's value of ``column`` (None before the first row)."""
        v = self.values.get(column)
        return v[-1] if v else None

    def array(self, column):
        """Every complete row's value of ``column`` (with ``keep``), a float array."""
        return np.array(self.values[column], float)

    def poll(self):
        """Read what the file gained. Returns (rows gained, sentences on what was seen: a
        restart, the file gone)."""
        events = []
        try:
            st = os.stat(self.path)
        except FileNotFoundError:
            if self.exists:
                events.append(f"{self.path.name} is gone (its logger restarting?): waiting for it")
                self._reset()
                self.restarts += 1
            return 0, events
        ident = (st.st_dev, st.st_ino)
        why = None
        if self.exists and ident != self.ident:
            why = "replaced by a new file"
        elif self.exists and st.st_size < self.offset:
            why = f"truncated from {self.offset} to {st.st_size} bytes"
        with open(self.path, "rb") as f:
            if why is None and self.head:
                if f.read(len(self.head)) != self.head:
                    why = "rewritten from its start"
            if why:
                events.append(
                    f"{self.path.name} {why} (its logger restarted?): read again from its start"
                )
                self._reset()
                self.restarts += 1
            self.ident = ident
            f.seek(self.offset)
            new = f.read()
        if len(self.head) < HEAD_BYTES:
            self.head = (self.head + new)[:HEAD_BYTES]
        self.offset += len(new)
        data = self.pending + new
        end = data.rfind(b"\n")
        if end < 0:
            self.pending = data
            return 0, events
        self.pending = data[end + 1 :]
        return self._parse(data[: end + 1]), events

    def _parse(self, data):
        text = data.decode("utf-8", errors="replace")
        if self.header is None:
            text = text.removeprefix("\ufeff")
        gained = 0
        for row in csv.reader(text.splitlines()):
            if self.header is None:
                if not row or row[0].lstrip().startswith("#") or not "".join(row).strip():
                    continue
                self.header = [c.strip() for c in row]
                self.index = {c: self.header.index(c) for c in self.columns if c in self.header}
                continue
            if not "".join(row).strip():
                continue
            try:
                vals = {c: float(row[i]) for c, i in self.index.items()}
            except (ValueError, IndexError):
                self.bad_rows += 1
                continue
            gained += 1
            for c, v in vals.items():
                if self.keep:
                    self.values[c].append(v)
                else:
                    self.values[c] = [v]
        self.rows += gained
        return gained


@dataclass(frozen=True)
class Run:
    """A coil-on run in the navigation: its first and last coil-on epochs (s) and whether the
    coil-off window after it has begun (``ended``)."""

    start_s: float
    end_s: float
    ended: bool


def coil_runs(time_s, current_A, *, settle_s=SETTLE_S):
    """The coil-on runs of the navigation (``time_s``, ``current_A``: (N,) s and A), in time
    order. Coil-off gaps shorter than ``settle_s`` (a dropped current reading) do not split a
    run; a run has ended once the navigation goes on ``settle_s`` past it with the coil off."""
    t, on = np.asarray(time_s, float), np.asarray(current_A, float) != 0
    t_on = t[on]
    if not t_on.size:
        return []
    cut = np.flatnonzero(np.diff(t_on) > settle_s)
    starts = np.concatenate([[t_on[0]], t_on[cut + 1]])
    ends = np.concatenate([t_on[cut], [t_on[-1]]])
    last = t[-1]
    return [
        Run(float(a), float(b), bool(k < len(ends) - 1 or last - b >= settle_s))
        for k, (a, b) in enumerate(zip(starts, ends))
    ]


class PassFollower:
    """The three streams of a pass directory, followed (``Tail``): what each has seen, and
    what it says (``poll``: restarts; ``waiting``: a stream that has not reached a time)."""

    def __init__(self, directory, *, settle_s=SETTLE_S):
        self.directory = Path(directory)
        self.settle_s = settle_s
        self.tails = {
            "nav.csv": Tail(self.directory / "nav.csv", ("time_s", "current_A"), keep=True),
            "sensors.csv": Tail(self.directory / "sensors.csv"),
            "monitor.csv": Tail(self.directory / "monitor.csv"),
        }
        self.grew_at = {name: None for name in STREAMS}  # wall clock of the last growth

    def poll(self, now):
        """Look at every stream once (``now``: wall clock, s). Returns (rows gained in all,
        sentences)."""
        total, events = 0, []
        for name, tail in self.tails.items():
            gained, said = tail.poll()
            events += said
            if gained:
                self.grew_at[name] = now
            total += gained
        return total, events

    def runs(self):
        nav = self.tails["nav.csv"]
        if not nav.rows:
            return []
        return coil_runs(nav.array("time_s"), nav.array("current_A"), settle_s=self.settle_s)

    def reached(self):
        """The pass time (s) every stream present has reached (None before each has a row)."""
        times = [t.last() for t in self.tails.values() if t.exists]
        if not self.tails["sensors.csv"].exists or any(v is None for v in times):
            return None
        return min(times)

    def behind(self, time_s, now):
        """(name, sentence) for each stream that has not reached ``time_s``: where it is and
        how long ago (wall clock) it last grew."""
        out = []
        for name, tail in self.tails.items():
            if not tail.exists and name == "monitor.csv":
                continue
            last = tail.last()
            if last is not None and last >= time_s:
                continue
            at = "no row yet" if last is None else f"its last row is at {last:.1f} s"
            grew = self.grew_at[name]
            since = "" if grew is None else f", it last grew {now - grew:.0f} s ago"
            out.append((name, at + since))
        return out

    def doc(self, now):
        """What each stream has seen, for live.json."""
        return {
            name: {
                "present": tail.exists,
                "rows": tail.rows,
                "last_time_s": tail.last(),
                "restarts": tail.restarts,
                "bad_rows": tail.bad_rows,
                "row_being_written": tail.partial,
                "since_growth_s": None if self.grew_at[name] is None else now - self.grew_at[name],
            }
            for name, tail in self.tails.items()
        }


def check_watchable(directory):
    """InputError unless the pass's streams are the contract's CSV files (``watch`` follows
    those; a pass.toml naming other files or formats is solved by ``solve``). A missing
    pass.toml is waited for, not refused: returns whether it is there."""
    path = Path(directory) / "pass.toml"
    if not path.is_file():
        return False
    _, meta = read_toml(path, "file not found")
    for table, default in (("nav", "nav.csv"), ("monitor", "monitor.csv")):
        t = meta.get(table, {})
        if isinstance(t, dict) and (
            t.get("file", default) != default or t.get("format", "csv") != "csv"
        ):
            raise InputError(
                f"[{table}] names {t.get('file', default)!r} ({t.get('format', 'csv')}): watch "
                f"follows the contract's {default}; solve the pass with `arraycal solve`",
                path,
            )
    return True


def snapshot(directory, until_s):
    """The pass in ``directory`` read by the contract's readers (``read_pass``: every check,
    InputError naming file, line and column), every stream cut at ``until_s`` (s, inclusive).
    A last row still being written is left out (silently: it is waited for)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        p = read_pass(directory)
    for w in caught:
        if "line end" not in str(w.message):
            warnings.warn(w.message, stacklevel=2)
    return cut_pass(p, until_s)


def cut_pass(p, until_s):
    """``Pass`` p with its navigation, sensors and monitor up to ``until_s`` (s) only."""

    def series(s):
        keep = s.time_s <= until_s
        return Series(s.time_s[keep], s.b_nT[keep])

    keep = p.nav.time_s <= until_s
    nav = Nav(p.nav.time_s[keep], p.nav.pose[keep], p.nav.current_A[keep])
    sensors = {k: series(s) for k, s in p.sensors.items()}
    sensors = {k: s for k, s in sensors.items() if len(s.time_s) > 2}
    monitor = None if p.monitor is None else series(p.monitor)
    return dataclasses.replace(p, nav=nav, sensors=sensors, monitor=monitor)
