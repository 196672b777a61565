"""Pass directories and layout files of the file contract (``docs/formats.md``, v1)."""

import json
import warnings
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ..checks import number, positive
from ..data import Layout, Pass, Series
from ..errors import InputError
from ..model import CoilGeometry
from ..noise import NoiseSpec, TransferPrior
from . import sources
from .atomic import write_text
from .csvfile import read_table, release_unused, write_csv
from .projected import enu_positions, true_headings_deg
from .streams import MONITOR_COLUMNS, NAV_LIMITS, POSE_COLUMNS, read_sensors, within
from .tomlfile import SITE_KEYS, read_toml, unknown_keys

PASS_FORMAT = "arraycal-pass/1"
TABLES = ("coil", "timing", "noise", "site", "nav", "monitor", "time")  # pass.toml's [tables]
# the keys of the contract's own tables: others are warned of and ignored (another program's
# file may carry keys of its own; a typo left silent would leave its default in place)
KEYS = {
    "coil": ("side_x_m", "side_y_m", "turns", "lever_arm_m", "mounting_deg"),
    "timing": ("sensor_lag_s",),
    "site": SITE_KEYS,
}
MAX_COIL_SIDE_M = 100.0  # a boat's coil; larger is a unit error
MAX_TURNS = 100_000


# passes whose files together are larger are read one at a time (bytes): a parse holds the
# file's text and its table, about twice the file, until its arrays are made
TOGETHER_MAX_BYTES = 256 << 20


def read_passes(directories, monitor=None):
    """``read_pass`` of each directory, in order: two at a time (pyarrow parses without the
    GIL, so one pass's checks run while the next is parsed: 0.4 s of 1.2 s for two 100-sensor
    passes) while their files come to at most TOGETHER_MAX_BYTES (two 400-sensor passes, 1.6
    GB of text, read together peaked at 3.5 GB). A bad input raises the first directory's
    error, as reading them in turn would."""
    directories = list(directories)
    if len(directories) < 2 or sum(map(_files_size, directories)) > TOGETHER_MAX_BYTES:
        return [read_pass(d, monitor) for d in directories]
    with ThreadPoolExecutor(2) as pool:
        return list(pool.map(lambda d: read_pass(d, monitor), directories))


def _files_size(directory):
    try:
        return sum(f.stat().st_size for f in Path(directory).iterdir() if f.is_file())
    except OSError:
        return 0  # read_pass says what is wrong


def read_pass(directory, monitor=None):
    """Read and check a pass directory. Raises InputError naming the file and line on bad input.
    ``monitor`` (a path) replaces the monitor that pass.toml names (IAGA-2002 or CSV)."""
    d = Path(directory)
    try:
        d.stat()
    except OSError as err:  # missing, a dangling link, a symlink loop
        what = "pass directory not found" if isinstance(err, FileNotFoundError) else err.strerror
        raise InputError(what, d) from None
    if not d.is_dir():
        raise InputError("not a directory (a pass is a directory)", d)
    meta = _read_pass_toml(d / "pass.toml")
    toml = d / "pass.toml"
    coil = read_coil(meta.get("coil", {}), toml)
    lag = number(
        meta.get("timing", {}).get("sensor_lag_s", 0.0),
        "[timing] sensor_lag_s",
        toml,
        expect="a number of seconds (at most 60)",
        allowed=lambda v: abs(v) <= 60,
    )
    dead = {}
    sensors = read_sensors(d / "sensors.csv", dead)
    shift = sources.time_offsets(meta, toml)["sensors"]
    if shift:
        sensors = {k: Series(v.time_s + shift, v.b_nT) for k, v in sensors.items()}
    nav, mon = sources.navigation(d, meta), sources.monitor(d, meta, monitor)
    release_unused()  # the files' parsed columns are freed now: give their memory back
    return Pass(
        name=d.name,
        coil=coil,
        nav=nav,
        sensors=sensors,
        dead=dead,
        monitor=mon,
        sensor_lag_s=float(lag),
        site=meta.get("site"),
        noise=NoiseSpec.from_table(meta.get("noise", {}), d / "pass.toml"),
        monitor_prior=TransferPrior.from_table(meta.get("monitor", {}), toml),
        path=d,
        meta=meta,
    )


def _read_pass_toml(path):
    _, meta = read_toml(path, "file not found (every pass directory needs pass.toml)")
    fmt = meta.get("format")
    if fmt != PASS_FORMAT:
        raise InputError(f'format = {fmt!r}; this arraycal reads format = "{PASS_FORMAT}"', path)
    for key in TABLES:
        if key in meta and not isinstance(meta[key], dict):
            raise InputError(
                f"{key} must be a table ([{key}] and its keys below it), got {meta[key]!r}", path
            )
        wrong = key in KEYS and key in meta and unknown_keys(meta[key], KEYS[key], key)
        if wrong:
            warnings.warn(f"{path}: {wrong}: ignored", stacklevel=3)
    return meta


def read_coil(table, path):
    """The ``CoilGeometry`` of a ``[coil]`` table (pass.toml, plan.toml); defaults are the
    dataclass's."""
    default = CoilGeometry()
    return CoilGeometry(
        side_x_m=positive(
            table.get("side_x_m", default.side_x_m),
            "[coil] side_x_m",
            path,
            at_most=MAX_COIL_SIDE_M,
        ),
        side_y_m=positive(
            table.get("side_y_m", default.side_y_m),
            "[coil] side_y_m",
            path,
            at_most=MAX_COIL_SIDE_M,
        ),
        turns=number(
            table.get("turns", default.turns),
            "[coil] turns",
            path,
            expect=f"a positive whole number (at most {MAX_TURNS})",
            integer=True,
            allowed=lambda v: 0 < v <= MAX_TURNS,
        ),
    )


SIMULATED = "arraycal simulate "  # how simulate's note, heading each file it writes, begins
PASS_FILES = ("pass.toml", "nav.csv", "sensors.csv", "monitor.csv")


def clear_for_simulate(out, pass_names):
    """Make room in ``out`` for a simulate's passes ``pass_names``, layout.csv, truth.csv and
    truth.json: an InputError for any of those files there that no simulate wrote (field data,
    a layout of one's own: never overwritten); an earlier simulate's pass files removed (a
    monitor.csv that a pass without a monitor would leave beside the new files)."""
    passes = [out / name / f for name in pass_names for f in PASS_FILES]
    there = [f for f in passes + [out / "layout.csv", out / "truth.csv"] if f.is_file()]
    for f in there + [out / "truth.json"]:
        if f.is_file() and not _simulated(f):
            raise InputError(
                "exists and no `arraycal simulate` wrote it: simulate does not overwrite it "
                "(choose another --out)",
                f,
            )
    for f in there:
        if f in passes:
            f.unlink()


def _simulated(path):
    """Whether ``path`` is a file simulate wrote: its first line simulate's note (truth.json:
    simulate's keys)."""
    try:
        with open(path, encoding="utf-8-sig") as f:
            if path.suffix == ".json":
                return {"scenario", "config", "seed", "sensors"} <= set(json.load(f))
            return f.readline().startswith(f"# {SIMULATED}")
    except (OSError, UnicodeDecodeError, ValueError, TypeError):
        return False


def write_pass(p, directory, comments=()):
    """Write pass ``p`` as a contract directory (created; files written atomically);
    ``comments`` head pass.toml and the CSV files (for example what simulated them)."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    lines = [f"# {c}" for c in comments] + [
        f'format = "{PASS_FORMAT}"',
        "",
        "[coil]",
        f"side_x_m = {p.coil.side_x_m!r}",
        f"side_y_m = {p.coil.side_y_m!r}",
        f"turns = {int(p.coil.turns)}",
        "",
        "[timing]",
        f"sensor_lag_s = {float(p.sensor_lag_s)!r}",
    ]
    if p.site:
        lines += ["", "[site]"] + [
            f'{k} = "{v}"' if isinstance(v, str) else f"{k} = {float(v)!r}"
            for k, v in p.site.items()
        ]
    lines += ["", "[noise]"] + [f"{k} = {float(v)!r}" for k, v in p.noise.to_table().items()]
    write_text(d / "pass.toml", "\n".join(lines) + "\n")
    nav = {"time_s": p.nav.time_s}
    deg = np.degrees(p.nav.pose[:, 3:])
    nav.update({c: p.nav.pose[:, i] for i, c in enumerate(POSE_COLUMNS[:3])})
    nav.update({c: deg[:, i] for i, c in enumerate(POSE_COLUMNS[3:])})
    nav["current_A"] = p.nav.current_A
    write_csv(d / "nav.csv", nav, comments)
    ids = list(p.sensors)
    sid = np.concatenate([[s] * len(p.sensors[s].time_s) for s in ids])
    write_csv(
        d / "sensors.csv",
        {
            "time_s": np.concatenate([p.sensors[s].time_s for s in ids]),
            "sensor_id": sid,
            **{
                c: np.concatenate([p.sensors[s].b_nT[:, i] for s in ids])
                for i, c in enumerate(("bx_nT", "by_nT", "bz_nT"))
            },
        },
        comments,
    )
    if p.monitor is not None:
        write_csv(
            d / "monitor.csv",
            {
                "time_s": p.monitor.time_s,
                **{c: p.monitor.b_nT[:, i] for i, c in enumerate(MONITOR_COLUMNS[1:])},
            },
            comments,
        )


def read_layout(path, site=None):
    """Read layout.csv. Attitude columns are optional (NaN when absent), sigmas default to NaN.
    With a ``site``, positions may be WGS84 ``lat_deg, lon_deg, depth_m`` (depth below the sea
    surface, the site's height) or, with its ``crs``, ``easting_m, northing_m, depth_m`` instead
    of ``x_m, y_m, z_m``; headings ``heading_deg`` (true) or ``grid_heading_deg`` (from grid
    north), see ``arraycal.io.projected``. The optional ``clock`` column says which clock each
    sensor logs on (``read_clocks``)."""
    t = read_table(path)
    t.require(("sensor_id",))
    for c, (limit, unit) in {**NAV_LIMITS, "depth_m": (1e7, "m")}.items():
        if c != "time_s" and t.has(c):
            within(t.number(c), t, c, limit=(limit, unit))
    ids = [str(s) for s in t.text("sensor_id")]
    seen = {}
    for k, sid in enumerate(ids):
        if sid in seen:
            raise InputError(
                f"duplicate sensor_id '{sid}' (first on line {seen[sid]})",
                t.path,
                int(t.lines[k]),
                "sensor_id",
            )
        seen[sid] = int(t.lines[k])
    n = len(ids)
    pose = np.full((n, 6), np.nan)
    pose[:, :3] = enu_positions(t, site, "depth_m")
    above = np.flatnonzero(pose[:, 2] >= 0)
    if above.size:
        k = above[0]
        raise InputError(
            f"sensor '{ids[k]}' has z_m = {pose[k, 2]:g}: at or above the sea surface "
            "(z is up, negative below the surface)",
            t.path,
            int(t.lines[k]),
            "z_m",
        )
    heading = true_headings_deg(t, site, pose[:, :3], required=False)
    if heading is not None:
        pose[:, 3] = np.radians(heading)
    for i, c in enumerate(POSE_COLUMNS[4:]):
        if t.has(c):
            pose[:, 4 + i] = np.radians(t.number(c))
    sig = np.full((n, 2), np.nan)
    for i, c in enumerate(("sigma_h_m", "sigma_z_m")):
        if t.has(c):
            sig[:, i] = t.number(c)
            bad = np.flatnonzero(~(sig[:, i] > 0))
            if bad.size:
                raise InputError(f"{c} must be positive", t.path, int(t.lines[bad[0]]), c)
    clock = read_clocks(t, ids) if t.has("clock") else None
    return Layout(ids, pose, sig, t.path, clock)


SHARED_CLOCK, OWN_CLOCK = "shared", "own"


def read_clocks(t, ids):
    """The ``clock`` column of a layout table ``t``: per sensor None where it logs on the
    navigation's clock (``shared``, or an empty cell), its own id where it keeps a clock of its
    own (``own``), or a group's name (any other text: the sensors naming one group share one
    clock). The keywords are read in any case. A group named like a sensor on a clock of its own
    is refused (which clock would it be?)."""
    cells = [c.strip() for c in t.columns["clock"]]
    own = {sid for sid, c in zip(ids, cells) if c.lower() == OWN_CLOCK}
    out = []
    for k, (sid, c) in enumerate(zip(ids, cells)):
        if c in own and c != sid:
            raise InputError(
                f"clock group '{c}' has the name of sensor '{c}''s own clock: name the group "
                "otherwise",
                t.path,
                int(t.lines[k]),
                "clock",
            )
        if c.lower() in ("", SHARED_CLOCK):
            out.append(None)
        else:
            out.append(sid if c.lower() == OWN_CLOCK else c)
    return out


def clock_cells(layout):
    """The ``clock`` column ``write_layout`` writes for ``layout`` (None: it has none)."""
    if layout.clock is None or all(c is None for c in layout.clock):
        return None
    count = {}
    for c in layout.clock:
        count[c] = count.get(c, 0) + 1
    return np.array(
        [
            SHARED_CLOCK if c is None else OWN_CLOCK if c == sid and count[c] == 1 else c
            for sid, c in zip(layout.ids, layout.clock)
        ],
        dtype=object,
    )


def write_layout(layout, path, comments=()):
    cols = {"sensor_id": np.array(layout.ids, dtype=object)}
    cols.update({c: layout.pose[:, i] for i, c in enumerate(POSE_COLUMNS[:3])})
    if np.all(np.isfinite(layout.pose[:, 3:])):
        cols.update({c: np.degrees(layout.pose[:, 3 + i]) for i, c in enumerate(POSE_COLUMNS[3:])})
    if np.all(np.isfinite(layout.sigma_hz_m)):
        cols["sigma_h_m"], cols["sigma_z_m"] = layout.sigma_hz_m[:, 0], layout.sigma_hz_m[:, 1]
    clock = clock_cells(layout)
    if clock is not None:
        cols["clock"] = clock
    write_csv(path, cols, comments)
