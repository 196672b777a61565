"""Scenario files (TOML, ``format = "arraycal-scenario/1"``): what ``simulate`` runs.

A scenario describes the coil, the geomagnetic field and monitor, the equipment grades and the
named configurations that combine them, the sensors (truth), the nominal layout the crew believes,
and the passes as legs: coil-off periods and straight coil-on lines with their motion
disturbances; and the real sea's departures from the paper's error model (``arraycal.realism``):
``[sensor_drift]`` (offset drift, random walk, tilt creep), the monitor's transfer (``[monitor]``
``gain``, ``lag_s``, ``interval_s``, ``stamp``) and ``[sensor_clocks]`` (sensors on their own
clock). ``scenarios/paper.toml`` documents every key.
"""

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .checks import number, positive
from .errors import InputError
from .io.passdir import read_coil
from .io.tomlfile import read_toml
from .model import CoilGeometry
from .realism import IDENTITY, STAMPS, MonitorTransfer, SensorClocks, SensorDrift

SCENARIO_FORMAT = "arraycal-scenario/1"


@dataclass(frozen=True)
class NavGrade:
    position_noise_m: float = 0.05
    heading_bias_deg: float = 0.1
    attitude_bias_deg: float = 0.02
    heading_noise_deg: float = 0.1
    attitude_noise_deg: float = 0.1


@dataclass(frozen=True)
class MagGrade:
    noise_nT: float = 0.1
    orthogonality_deg: float = 0.1
    linearity_rel: float = 1e-4
    scale_rel: float = 1e-3


@dataclass(frozen=True)
class Leg:
    """A coil-off period (``start_m`` is None) or a straight coil-on line, with its disturbances."""

    duration_s: float
    coil_on: bool
    start_m: tuple | None = None
    end_m: tuple | None = None
    heading_deg: float | None = None  # mean heading; None: the line's bearing
    speed_jitter_mps: float = 0.0
    speed_jitter_interval_s: float = 0.2
    offset_sines: tuple = ()  # (axis, amplitude m, period s)
    heading_sines: tuple = ()  # (amplitude deg, period s)
    pitch_sines: tuple = ()
    roll_sines: tuple = ()

    @property
    def bearing_deg(self):
        d = np.subtract(self.end_m, self.start_m)
        return float(np.degrees(np.arctan2(d[0], d[1])) % 360.0)


@dataclass(frozen=True)
class PassPlan:
    name: str
    start_time_s: float
    legs: tuple


@dataclass(frozen=True)
class Config:
    """One equipment configuration: grades and rates, and the paper's result where it has one."""

    name: str
    nav: NavGrade
    mag: MagGrade
    nav_hz: float
    sensor_hz: float
    monitor_hz: float
    paper_result: tuple | None = None
    full_target: tuple | None = None  # the full method's accuracy target, where one is set


@dataclass
class Scenario:
    name: str
    coil: CoilGeometry
    current_A: float
    moment_error_rel: float
    stable_enu_nT: np.ndarray
    random_nT: float
    drift_start_nT: tuple
    drift_end_nT: tuple
    monitor: bool
    monitor_noise_nT: float
    monitor_noise_distribution: str
    sensor_averaging: bool
    averaging_substeps: int
    clock_offset_s: float
    noise_distribution: str
    bias_distribution: str
    sensor_error_distribution: str
    full_scale_nT: float
    configs: dict
    default_config: str
    sensor_ids: list
    sensor_pose: np.ndarray  # (K, 6) m, rad
    layout: dict
    passes: list
    solver: dict = field(default_factory=dict)
    path: Path | None = None
    text: str = ""
    # sensor knocked between passes: {(sensor id, pass name): pose change (6,) m/rad}, applied
    # in that pass (``[[moves]] sensor, pass, dx_m, dy_m, dz_m, dheading_deg, dpitch_deg,
    # droll_deg``)
    moves: dict = field(default_factory=dict)
    sensor_drift: SensorDrift = field(default_factory=SensorDrift)
    monitor_transfer: MonitorTransfer = field(default_factory=MonitorTransfer)
    sensor_clocks: SensorClocks = field(default_factory=SensorClocks)

    def sensor_pose_in(self, pass_name):
        """True sensor poses (K, 6) m/rad during pass ``pass_name``: with its moves."""
        pose = self.sensor_pose.copy()
        for (sid, name), change in self.moves.items():
            if name == pass_name:
                pose[self.sensor_ids.index(sid)] += change
        return pose

    def config(self, name=None):
        """The named configuration (``"H-H(5)"`` or ``"H-H5"``); the default if ``name`` is None."""
        name = self.default_config if name is None else name
        norm = {_norm(k): k for k in self.configs}
        if _norm(name) not in norm:
            raise InputError(
                f"no configuration {name!r}; this scenario has {', '.join(self.configs)}", self.path
            )
        return self.configs[norm[_norm(name)]]


def _norm(name):
    return name.replace("(", "").replace(")", "").replace(" ", "").upper()


def load_scenario(path):
    """Read and check a scenario TOML file. Raises InputError naming the file and key.

    A scenario may start from another: ``base = "paper.toml"`` (relative to the file; a base's
    own base relative to the base) takes every
    table of the base and overrides it table by table (arrays such as [[sensors]] and [[passes]]
    are replaced whole).
    """
    path = Path(path)
    text, data = read_toml(path, "scenario file not found")
    seen, here = {path.resolve()}, path.parent
    while "base" in data:
        base_path = here / str(data.pop("base"))  # relative to the file that names it
        if base_path.resolve() in seen:
            raise InputError("'base' refers back to itself", path)
        seen.add(base_path.resolve())
        _, base = read_toml(base_path, "scenario file not found")
        data, here = _merge(base, data), base_path.parent
    return scenario_from_dict(data, path, text)


def _merge(base, over):
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(base[k], v) if isinstance(v, dict) and isinstance(base.get(k), dict) else v
    return out


def scenario_from_dict(data, path=None, text=""):
    r = _Reader(data, path)
    if data.get("format") != SCENARIO_FORMAT:
        raise InputError(f'format = {data.get("format")!r}; expected "{SCENARIO_FORMAT}"', path)
    coil = read_coil(r.get("coil", {}), path)
    grades_nav = {
        k: NavGrade(**r.fields(f"grades.nav.{k}", NavGrade))
        for k in r.get("grades.nav", {"high": {}})
    }
    grades_mag = {
        k: MagGrade(**r.fields(f"grades.mag.{k}", MagGrade))
        for k in r.get("grades.mag", {"high": {}})
    }
    configs = {}
    for name, c in r.get("configs", {"default": {"nav": "high", "mag": "high"}}).items():
        key = f"configs.{name}"
        nav, mag = c.get("nav", "high"), c.get("mag", "high")
        if nav not in grades_nav or mag not in grades_mag:
            raise InputError(f"[{key}] names grade nav={nav!r} mag={mag!r}, not in [grades]", path)
        rate = r.num(f"{key}.rate_hz", r.num("sampling.rate_hz", 5.0, pos=True), pos=True)
        res = c.get("paper_result")
        configs[name] = Config(
            name,
            grades_nav[nav],
            grades_mag[mag],
            nav_hz=r.num(f"{key}.nav_hz", rate, pos=True),
            sensor_hz=r.num(f"{key}.sensor_hz", rate, pos=True),
            monitor_hz=r.num(f"{key}.monitor_hz", rate, pos=True),
            paper_result=tuple(res) if res else None,
            full_target=tuple(c["full_target"]) if "full_target" in c else None,
        )
    sensors = r.get("sensors", None)
    if not sensors:
        raise InputError("no [[sensors]] in the scenario", path)
    ids, pose = [], []
    for k, s in enumerate(sensors):
        sid = str(s.get("id", f"S{k + 1}"))
        if sid in ids:
            raise InputError(f"[[sensors]] #{k + 1}: duplicate id {sid!r}", path)
        ids.append(sid)
        # position required, attitude 0 unless given
        p = [r.num(f"sensors.{k}.{c}", None) for c in ("x_m", "y_m", "z_m")]
        p += [r.num(f"sensors.{k}.{c}", 0.0) for c in ("heading_deg", "pitch_deg", "roll_deg")]
        if p[2] >= 0:
            raise InputError(f"[[sensors]] {sid}: z_m = {p[2]} is not below the surface", path)
        pose.append(p[:3] + list(np.radians(p[3:])))
    passes = [_pass(r, k) for k in range(len(r.get("passes", None) or []))]
    if not passes:
        raise InputError("no [[passes]] in the scenario", path)
    default = data.get("default_config", next(iter(configs)))
    scen = Scenario(
        name=str(data.get("name", path.stem if path else "scenario")),
        coil=coil,
        current_A=r.num("coil.current_A", 25.0, pos=True),
        moment_error_rel=r.num("coil.moment_error_rel", 0.0),
        stable_enu_nT=np.array(
            r.get("geomagnetic.stable_enu_nT", [-3000.0, 33800.0, -36800.0]), float
        ),
        random_nT=r.num("geomagnetic.random_nT", 0.0),
        drift_start_nT=tuple(r.get("geomagnetic.drift_start_nT", [0.0, 0.0])),
        drift_end_nT=tuple(r.get("geomagnetic.drift_end_nT", [0.0, 0.0])),
        monitor=bool(r.get("monitor.present", True)),
        monitor_noise_nT=r.num("monitor.noise_nT", 0.1),
        monitor_noise_distribution=r.choice("monitor.noise_distribution", "uniform"),
        sensor_averaging=bool(r.get("sampling.sensor_averaging", True)),
        averaging_substeps=int(r.num("sampling.averaging_substeps", 8, pos=True)),
        clock_offset_s=r.num("sampling.clock_offset_s", 0.0),
        noise_distribution=r.choice("error_model.noise_distribution", "gaussian"),
        bias_distribution=r.choice("error_model.bias_distribution", "sign"),
        sensor_error_distribution=r.choice("error_model.sensor_error_distribution", "uniform"),
        full_scale_nT=r.num("error_model.full_scale_nT", 100_000.0, pos=True),
        configs=configs,
        default_config=default,
        sensor_ids=ids,
        sensor_pose=np.array(pose),
        layout=dict(r.get("layout", {})),
        passes=passes,
        solver=dict(r.get("solver", {})),
        path=path,
        text=text,
        moves=_moves(r, ids),
        sensor_drift=SensorDrift(**r.fields("sensor_drift", SensorDrift, at_least=0.0)),
        monitor_transfer=_monitor_transfer(r),
        sensor_clocks=_sensor_clocks(r, ids),
    )
    scen.config(default)
    return scen


def _moves(r, ids):
    out = {}
    for k in range(len(r.get("moves", []) or [])):
        sid = str(r.get(f"moves.{k}.sensor", None))
        if sid not in ids:
            raise InputError(f"[[moves]] #{k + 1}: no sensor {sid!r} in [[sensors]]", r.path)
        name = str(r.get(f"moves.{k}.pass", None))
        d = [r.num(f"moves.{k}.{c}", 0.0) for c in ("dx_m", "dy_m", "dz_m")]
        a = [r.num(f"moves.{k}.{c}", 0.0) for c in ("dheading_deg", "dpitch_deg", "droll_deg")]
        out[(sid, name)] = np.array(d + list(np.radians(a)))
    return out


def _monitor_transfer(r):
    gain, what = r.get("monitor.gain", 1.0), "'monitor.gain'"
    expect = "a number, [e, n, u] or 3 rows of 3 numbers"
    if not isinstance(gain, list):
        g = number(gain, what, r.path, expect=expect) * np.eye(3)
    elif len(gain) == 3 and all(isinstance(row, list) and len(row) == 3 for row in gain):
        g = np.array([[number(v, what, r.path, expect=expect) for v in row] for row in gain])
    elif len(gain) == 3 and not any(isinstance(v, list) for v in gain):
        g = np.diag([number(v, what, r.path, expect=expect) for v in gain])
    else:
        raise InputError(f"{what} must be {expect}, got {gain!r}", r.path)
    interval = r.num_at_least("monitor.interval_s", 0.0)
    return MonitorTransfer(
        gain=IDENTITY if np.array_equal(g, IDENTITY) else tuple(map(tuple, g.tolist())),
        lag_s=r.num("monitor.lag_s", 0.0),
        interval_s=interval,
        stamp=r.choice("monitor.stamp", "centre", tuple(STAMPS)),
    )


def _sensor_clocks(r, ids):
    table = r.get("sensor_clocks", {})
    keys = {"own", "offset_s", "drift_ppm", "distribution", "reference_time_s", "given"}
    if set(table) - keys:
        raise InputError(f"[sensor_clocks] unknown key(s) {sorted(set(table) - keys)}", r.path)
    own = table.get("own", [])
    own = list(ids) if own == "all" else own
    if not isinstance(own, list):
        raise InputError("'sensor_clocks.own' must be \"all\" or a list of sensor ids", r.path)
    given = {}
    for sid, value in table.get("given", {}).items():
        if not isinstance(value, list) or len(value) != 2:
            raise InputError(f"'sensor_clocks.given.{sid}' must be [offset_s, drift_ppm]", r.path)
        given[sid] = tuple(number(v, f"'sensor_clocks.given.{sid}'", r.path) for v in value)
    for sid in list(map(str, own)) + list(given):
        if sid not in ids:
            raise InputError(f"[sensor_clocks] names sensor {sid!r}, not in [[sensors]]", r.path)
    own = set(map(str, own)) | set(given)
    ref = r.get("sensor_clocks.reference_time_s", None)
    return SensorClocks(
        own=tuple(sid for sid in ids if sid in own),
        offset_s=r.num_at_least("sensor_clocks.offset_s", 0.0),
        drift_ppm=r.num_at_least("sensor_clocks.drift_ppm", 0.0),
        distribution=r.choice("sensor_clocks.distribution", "gaussian"),
        reference_time_s=None if ref is None else r.num("sensor_clocks.reference_time_s", 0.0),
        given=given,
    )


def _pass(r, k):
    p = r.get(f"passes.{k}", None)
    legs = tuple(_leg(r, f"passes.{k}.legs.{j}") for j in range(len(p.get("legs", []))))
    if not any(leg.coil_on for leg in legs):
        raise InputError(f"pass {k + 1} has no coil-on leg", r.path)
    return PassPlan(
        str(p.get("name", f"pass{k + 1}")), r.num(f"passes.{k}.start_time_s", 0.0), legs
    )


def pass_plan(table, path=None):
    """A ``PassPlan`` from one ``[[passes]]`` table (for example ``arrays.line_pass``)."""
    return _pass(_Reader({"passes": [table]}, path), 0)


def _leg(r, key):
    on = r.choice(f"{key}.coil", "off", ("on", "off")) == "on"
    dur = r.num(f"{key}.duration_s", None, pos=True)
    if not on:
        return Leg(dur, False)

    def sines(name, width):
        value = r.get(f"{key}.{name}", [])
        if any(len(s) != width for s in value):
            raise InputError(f"[{key}] {name}: each entry needs {width} numbers", r.path)
        return tuple(tuple(float(x) for x in s) for s in value)

    start, end = r.get(f"{key}.start_m", None), r.get(f"{key}.end_m", None)
    if start is None or end is None or len(start) != 3 or len(end) != 3:
        raise InputError(f"[{key}] a coil-on leg needs start_m and end_m = [x, y, z]", r.path)
    return Leg(
        dur,
        True,
        tuple(map(float, start)),
        tuple(map(float, end)),
        r.get(f"{key}.heading_deg", None),
        r.num(f"{key}.speed_jitter_mps", 0.0),
        r.num(f"{key}.speed_jitter_interval_s", 0.2, pos=True),
        sines("offset_sines", 3),
        sines("heading_sines", 2),
        sines("pitch_sines", 2),
        sines("roll_sines", 2),
    )


_REQUIRED = object()


class _Reader:
    """Dotted-key access to a TOML dict with errors that name the file and the key."""

    def __init__(self, data, path):
        self.data, self.path = data, path

    def get(self, key, default):
        node = self.data
        for part in key.split("."):
            if isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            elif isinstance(node, dict) and part in node:
                node = node[part]
            else:
                if default is _REQUIRED:
                    raise InputError(f"missing key '{key}'", self.path)
                return default
        return node

    def num(self, key, default, pos=False):
        """A number; ``default`` None means the key is required."""
        value = self.get(key, _REQUIRED if default is None else default)
        if pos:
            return positive(value, f"'{key}'", self.path)
        return number(value, f"'{key}'", self.path)

    def num_at_least(self, key, default, low=0.0):
        """A number >= ``low`` (a 1-sigma: 0 or more)."""
        value = self.num(key, default)
        if value < low:
            raise InputError(f"'{key}' must be at least {low:g}, got {value!r}", self.path)
        return value

    def choice(self, key, default, allowed=("gaussian", "uniform", "sign")):
        value = self.get(key, default)
        if value not in allowed:
            raise InputError(f"'{key}' must be one of {allowed}, got {value!r}", self.path)
        return value

    def fields(self, key, cls, at_least=None):
        """The numbers of table ``key``, each a field of ``cls`` (and >= ``at_least``)."""
        table = self.get(key, {})
        unknown = set(table) - set(cls.__dataclass_fields__)
        if unknown:
            raise InputError(f"[{key}] unknown key(s) {sorted(unknown)}", self.path)
        if at_least is None:
            return {k: self.num(f"{key}.{k}", None) for k in table}
        return {k: self.num_at_least(f"{key}.{k}", None, at_least) for k in table}
