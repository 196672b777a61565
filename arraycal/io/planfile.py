"""Files of ``arraycal plan``: plan.toml (how to plan, an extension of the contract), and the
outputs plan.csv, predicted.csv, route.csv, plan.geojson, plan.gpx and plan.json (written last).

plan.toml (every table and key optional)::

    format = "arraycal-plan/1"
    [survey]   speed_mps = 2.0, transit_speed_mps, turn_s = 60, background_s = 20,
               sample_hz = 5, coil_z_m = 0, budget_s (sailing time a plan may take)
    [target]   position_m = 0.05, attitude_deg = 0.2       # on 1-sigma
    [coil]     side_x_m = 1.8, side_y_m = 1.8, turns = 200, current_A = 25
    [noise]    grade = "low" | "high", and/or any key of pass.toml's [noise]
    [area]     boundary = [[x, y], ...]                      # site ENU m
    [[area.keep_out]]  name = "pier", polygon = [[x, y], ...]
    [followup] max_lines = 60
    [site]     lat_deg, lon_deg, height_m                   # for GeoJSON and GPX
"""

import dataclasses
import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..checks import number, positive
from ..errors import InputError
from ..frames import cov_m_deg
from ..geodesy import Site, enu2geodetic
from ..geometry import PlanLine, SurveyArea
from ..noise import NoiseSpec
from ..settings import GRADES, PlanSettings, Survey
from .atomic import write_text
from .csvfile import read_table, write_csv
from .passdir import read_coil
from .solution import POSE, SIGMA, json_safe, site_doc
from .tomlfile import SITE_KEYS, read_toml, unknown_keys

PLAN_FORMAT = "arraycal-plan/1"
PLAN_COLUMNS = ("track_id", "x0_m", "y0_m", "x1_m", "y1_m", "speed_mps")


# the keys of each table (``[noise]``'s are ``NoiseSpec``'s, checked by it)
KEYS = {
    "survey": (
        "speed_mps",
        "transit_speed_mps",
        "turn_s",
        "background_s",
        "sample_hz",
        "coil_z_m",
        "budget_s",
    ),
    "target": ("position_m", "attitude_deg"),
    "coil": ("side_x_m", "side_y_m", "turns", "current_A"),
    "area": ("boundary", "keep_out"),
    "followup": ("max_lines",),
    "site": SITE_KEYS,
}


@dataclasses.dataclass
class PlanConfig:
    survey: Survey
    settings: PlanSettings
    area: SurveyArea
    site: Site | None = None


def read_plan_config(path=None, grade=None, **overrides):
    """plan.toml (or the defaults when ``path`` is None), then ``grade`` and ``overrides``
    (PlanSettings or Survey field names) from the command line. Errors name the file and key."""
    data = {}
    if path is not None:
        path = Path(path)
        _, data = read_toml(path, "plan file not found")
        if data.get("format", PLAN_FORMAT) != PLAN_FORMAT:
            raise InputError(f"format = {data['format']!r}; expected {PLAN_FORMAT!r}", path)
    unknown = set(data) - {
        "format",
        "survey",
        "target",
        "coil",
        "noise",
        "area",
        "followup",
        "site",
    }
    if unknown:
        raise InputError(f"unknown table(s) {sorted(unknown)}", path)
    for name, table in data.items():
        if name != "format" and not isinstance(table, dict):
            raise InputError(f"{name} must be a table ([{name}]), got {table!r}", path)
        wrong = name in KEYS and unknown_keys(table, KEYS[name], name)
        if wrong:
            raise InputError(wrong, path)
    survey_t, target, coil_t = data.get("survey", {}), data.get("target", {}), data.get("coil", {})
    noise_t = dict(data.get("noise", {}))
    g = grade or noise_t.pop("grade", "low")
    if not isinstance(g, str) or g not in GRADES:
        raise InputError(f"[noise] grade must be one of {sorted(GRADES)}, got {g!r}", path)
    NoiseSpec.from_table(noise_t, path)  # checks the keys and values
    noise = dataclasses.replace(GRADES[g], **{k: float(v) for k, v in noise_t.items()})

    def num(table, key, default, name):
        v = table.get(key, default)
        return None if v is None else positive(v, f"[{name}] {key}", path)

    s, p = Survey(), PlanSettings()
    survey = Survey(
        read_coil(coil_t, path),
        num(coil_t, "current_A", s.current_A, "coil"),
        noise,
        num(survey_t, "speed_mps", s.speed_mps, "survey"),
        num(survey_t, "sample_hz", s.sample_hz, "survey"),
        number(survey_t.get("coil_z_m", s.coil_z_m), "[survey] coil_z_m", path),
        num(survey_t, "background_s", s.background_s, "survey"),
    )
    fu = data.get("followup", {})
    settings = PlanSettings(
        target_position_m=num(target, "position_m", p.target_position_m, "target"),
        target_attitude_deg=num(target, "attitude_deg", p.target_attitude_deg, "target"),
        turn_s=num(survey_t, "turn_s", p.turn_s, "survey"),
        transit_speed_mps=num(survey_t, "transit_speed_mps", p.transit_speed_mps, "survey"),
        budget_s=num(survey_t, "budget_s", p.budget_s, "survey"),
        max_followup_lines=int(num(fu, "max_lines", p.max_followup_lines, "followup")),
    )
    unknown = [k for k in overrides if not hasattr(survey, k) and not hasattr(settings, k)]
    if unknown:  # a caller's typo (bugdet_s) would leave the default in place
        raise TypeError(f"read_plan_config() got unknown setting(s) {unknown}")
    survey_over = {k: v for k, v in overrides.items() if v is not None and hasattr(survey, k)}
    plan_over = {k: v for k, v in overrides.items() if v is not None and hasattr(settings, k)}
    survey = dataclasses.replace(survey, **survey_over)
    settings = dataclasses.replace(settings, **plan_over)
    area_t = data.get("area", {})
    boundary = _polygon(area_t["boundary"], "area.boundary", path) if "boundary" in area_t else None
    keep = area_t.get("keep_out", [])
    keep = keep if isinstance(keep, list) else [keep]  # ([area.keep_out]: one, as a table)
    for i, k in enumerate(keep):
        if not isinstance(k, dict):
            raise InputError(f"[[area.keep_out]] #{i + 1} must be a table (name, polygon)", path)
        wrong = unknown_keys(k, ("name", "polygon"), f"area.keep_out #{i + 1}")
        if wrong:
            raise InputError(wrong, path)
    polys = [
        _polygon(k.get("polygon"), f"area.keep_out #{i + 1}", path) for i, k in enumerate(keep)
    ]
    names = [str(k.get("name", f"keep-out {i + 1}")) for i, k in enumerate(keep)]
    try:
        area = SurveyArea(boundary, polys, names)
    except InputError as err:
        raise InputError(err.what, path) from None
    site = Site.from_table(data["site"], path) if "site" in data else None
    return PlanConfig(survey, settings, area, site)


def _polygon(value, key, path):
    try:
        arr = np.asarray(value, float)
    except (TypeError, ValueError):
        arr = None
    if arr is None or arr.ndim != 2 or arr.shape[1] != 2 or len(arr) < 3:
        raise InputError(f"[{key}] must be a list of at least three [x_m, y_m] points", path)
    return arr


def write_plan(plan, out, config, inputs):
    """Write plan.csv, predicted.csv, route.csv, GeoJSON and GPX (with a site), and plan.json
    last."""
    out = Path(out)
    head = [
        f"{PLAN_FORMAT} {plan.kind} plan, arraycal {__version__}",
        f"background_s = {plan.survey.background_s}",
        f"turn_s = {plan.settings.turn_s}",
    ]
    lines = plan.lines
    write_csv(
        out / "plan.csv",
        {
            "track_id": np.array([ln.track_id for ln in lines], dtype=object),
            "x0_m": np.array([ln.start[0] for ln in lines], float),
            "y0_m": np.array([ln.start[1] for ln in lines], float),
            "x1_m": np.array([ln.end[0] for ln in lines], float),
            "y1_m": np.array([ln.end[1] for ln in lines], float),
            "speed_mps": np.full(len(lines), plan.survey.speed_mps),
            "purpose": np.array([ln.purpose for ln in lines], dtype=object),
            "length_m": np.array([ln.length_m for ln in lines], float),
        },
        head,
    )
    write_csv(out / "predicted.csv", _predicted_columns(plan), head[:1])
    route = _route(plan)
    write_csv(
        out / "route.csv",
        {
            "leg": np.array([r[0] for r in route], dtype=object),
            "kind": np.array([r[1] for r in route], dtype=object),
            "x_m": np.array([r[2] for r in route], float),
            "y_m": np.array([r[3] for r in route], float),
        },
        head[:1] + ["waypoints in sailing order: coil-on lines and the transits between them"],
    )
    if config.site is not None:
        write_text(out / "plan.geojson", json.dumps(geojson(plan, config.site), indent=1) + "\n")
        write_text(out / "plan.gpx", gpx(plan, config.site))
    doc = {
        "format": PLAN_FORMAT,
        "arraycal_version": __version__,
        **summary_doc(plan.summary()),
        "survey": json_safe(dataclasses.asdict(plan.survey)),
        "settings": json_safe(dataclasses.asdict(plan.settings)),
        "site": site_doc(config.site),
        "inputs": inputs,
    }
    write_text(out / "plan.json", json.dumps(json_safe(doc), indent=1) + "\n")


def summary_doc(summary):
    """A ``PlanSummary`` as plan.json (and ``--json``) write it."""
    return {
        "kind": summary.kind,
        "lines": summary.lines,
        "coil_on_length_m": summary.coil_on_length_m,
        "transit_length_m": summary.transit_length_m,
        "sailing_time_s": summary.sailing_time_s,
        "target": {
            "position_m": summary.target.position_m,
            "attitude_deg": summary.target.attitude_deg,
        },
        "sensors": summary.sensors,
        "missing_target": summary.missing_target,
        "worst_position": {
            "sensor_id": summary.worst_position_sensor,
            "sigma_m": summary.worst_position_sigma_m,
        },
        "worst_attitude_deg": summary.worst_attitude_deg,
    }


def _predicted_columns(plan):
    p = plan.prediction
    sig = np.array([np.sqrt(np.diag(cov_m_deg(c))) for c in p.cov]).reshape(-1, 6)
    cols = {"sensor_id": np.array(p.sensor_ids, dtype=object)}
    cols.update({c: sig[:, i] for i, c in enumerate(SIGMA)})
    cols["sigma_position_m"] = p.sigma_position_m
    cols["sigma_attitude_deg"] = p.sigma_attitude_deg
    if plan.before is not None:
        cols["sigma_position_before_m"] = plan.before.sigma_position_m
        cols["sigma_attitude_before_deg"] = plan.before.sigma_attitude_deg
    meets = p.meets(plan.settings.target)
    cols["meets_target"] = np.array(["yes" if m else "no" for m in meets], dtype=object)
    cols["note"] = np.array([plan.notes.get(s, "") for s in p.sensor_ids], dtype=object)
    return cols


def _route(plan):
    rows = []
    for i, ln in enumerate(plan.lines):
        rows += [(ln.track_id, "line", *ln.start), (ln.track_id, "line", *ln.end)]
        if i < len(plan.transits):
            name = f"{ln.track_id}-{plan.lines[i + 1].track_id}"
            rows += [(name, "transit", *w) for w in plan.transits[i]]
    return rows


def geojson(plan, site):
    """RFC 7946 FeatureCollection: one LineString per coil-on line and per transit, WGS84
    [lon, lat] (no 'crs' member: RFC 7946 coordinates are WGS84 by definition)."""

    def coords(xy):
        xy = np.asarray(xy, float)
        lat, lon, _ = enu2geodetic(site, xy[:, 0], xy[:, 1])
        return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lon, lat)]

    feats = []
    for i, ln in enumerate(plan.lines):
        feats.append(
            {
                "type": "Feature",
                "geometry": {"type": "LineString", "coordinates": coords([ln.start, ln.end])},
                "properties": {
                    "track_id": ln.track_id,
                    "kind": "line",
                    "order": i + 1,
                    "purpose": ln.purpose,
                    "speed_mps": plan.survey.speed_mps,
                    "length_m": round(ln.length_m, 2),
                },
            }
        )
        if i < len(plan.transits):
            feats.append(
                {
                    "type": "Feature",
                    "geometry": {"type": "LineString", "coordinates": coords(plan.transits[i])},
                    "properties": {"kind": "transit", "order": i + 1, "coil": "off"},
                }
            )
    return {"type": "FeatureCollection", "features": feats}


def gpx(plan, site):
    """GPX 1.1: one route per coil-on line (start and end points) and the transits between."""
    out = [
        '<?xml version="1.0" encoding="UTF-8"?>',
        f'<gpx version="1.1" creator="arraycal {__version__}" '
        'xmlns="http://www.topografix.com/GPX/1/1">',
    ]
    for i, ln in enumerate(plan.lines):
        xy = [ln.start, ln.end]
        if i < len(plan.transits):
            xy += [tuple(w) for w in plan.transits[i][1:-1]]
        lat, lon, _ = enu2geodetic(site, [p[0] for p in xy], [p[1] for p in xy])
        out.append(f"  <rte><name>{escape(ln.track_id)}</name><desc>{escape(ln.purpose)}</desc>")
        names = ["start", "end"] + [f"transit {k + 1}" for k in range(len(xy) - 2)]
        for a, b, n in zip(lat, lon, names):
            out.append(f'    <rtept lat="{a:.8f}" lon="{b:.8f}"><name>{escape(n)}</name></rtept>')
        out.append("  </rte>")
    out.append("</gpx>")
    return "\n".join(out) + "\n"


def read_plan(path):
    """plan.csv: the lines in sailing order and the coil-off background (s) of its header."""
    t = read_table(path, PLAN_COLUMNS)
    xy = t.numbers(("x0_m", "y0_m", "x1_m", "y1_m"))
    speed = t.number("speed_mps")
    bad = np.flatnonzero(~(speed > 0))
    if bad.size:
        raise InputError("speed_mps must be positive", t.path, int(t.lines[bad[0]]), "speed_mps")
    short = np.flatnonzero(np.hypot(xy[:, 2] - xy[:, 0], xy[:, 3] - xy[:, 1]) < 1.0)
    if short.size:
        raise InputError("line shorter than 1 m", t.path, int(t.lines[short[0]]), "x1_m")
    ids = t.text("track_id")
    purpose = t.columns.get("purpose", ["initial"] * len(t))
    lines = [
        PlanLine(str(i), (a, b), (c, d), str(p)) for i, (a, b, c, d), p in zip(ids, xy, purpose)
    ]
    background = 20.0
    for row in Path(path).read_text(encoding="utf-8").splitlines():
        if row.startswith("#") and "background_s" in row and "=" in row:
            try:
                background = float(row.split("=", 1)[1])
            except ValueError:
                raise InputError(f"bad header line {row!r}", path) from None
    return lines, speed, background


def read_solution_poses(path):
    """solution.json as {sensor id: (pose (6,) m/rad, cov (6, 6) m/rad, status)}."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        out = {}
        for s in doc["sensors"]:
            pose = np.array([s[c] if s[c] is not None else np.nan for c in POSE], float)
            pose[3:] = np.radians(pose[3:])
            cov = np.array(s["covariance"]["matrix"], dtype=float)
            d = np.array([1, 1, 1] + [np.pi / 180] * 3)
            out[str(s["sensor_id"])] = (pose, cov * np.outer(d, d), str(s["status"]))
        return out
    except FileNotFoundError:
        raise InputError("solution file not found", path) from None
    except (ValueError, KeyError, TypeError) as err:
        raise InputError(
            f"not an arraycal solution.json ({type(err).__name__}: {err})", path
        ) from None


def escape(text):
    """``text`` as XML character data: &, < and > as entities (what xml.sax.saxutils.escape
    does, without its import of urllib.request, 45 ms of every command's start)."""
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
