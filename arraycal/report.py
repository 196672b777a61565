"""A self-contained HTML report of a solution or a plan directory: figures embedded (base64
PNG), every sensor's row, the shared parameters, the inputs and the version; readable offline
(no script, no external file)."""

import base64
import html
import json
from pathlib import Path

from . import __version__
from .errors import InputError
from .io.atomic import write_text
from .io.csvfile import read_table
from .io.fitfile import FIT_FILE, read_fit_series

STYLE = """
body { font-family: sans-serif; margin: 2em; color: #222; max-width: 1400px; }
table { border-collapse: collapse; font-size: 0.85em; margin: 1em 0; }
th, td { border: 1px solid #ccc; padding: 3px 7px; text-align: right; }
th { background: #eee; } td.text { text-align: left; }
tr.weak td { background: #fff4e0; } tr.unobservable td, tr.failed td { background: #fde8e8; }
img { max-width: 100%; border: 1px solid #ddd; margin: 0.5em 0; }
.note { color: #555; font-size: 0.9em; }
"""


def write_report(directory):
    """Write ``directory/report.html`` for a solution (solution.json) or plan (plan.json)
    directory; returns its path. For a solution the fit of each sensor is drawn into
    ``fits/<id>.png`` from the solve's ``fits.csv.gz`` (``io.fitfile``). Raises InputError if
    the directory does not exist or holds neither."""
    d = Path(directory)
    if not d.is_dir():
        raise InputError(
            "no such directory (give a solve or plan output directory)"
            if not d.exists()
            else "not a directory (give a solve or plan output directory)",
            d,
        )
    try:
        if (d / "solution.json").is_file():
            body = _solution_body(d)
        elif (d / "plan.json").is_file():
            body = _plan_body(d)
        else:
            raise InputError(
                "no solution.json or plan.json: not a solve or plan output directory", d
            )
    except (ValueError, KeyError, TypeError) as err:
        if isinstance(err, InputError):
            raise
        what = "solution.json" if (d / "solution.json").is_file() else "plan.json"
        raise InputError(
            f"not an arraycal {what} ({type(err).__name__}: {err})", d / what
        ) from None
    page = (
        f'<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8"><title>arraycal report: '
        f"{html.escape(d.name)}</title><style>{STYLE}</style></head><body>\n{body}\n"
        f'<p class="note">arraycal {__version__}; report of {html.escape(str(d.resolve()))}</p>'
        "</body></html>\n"
    )
    write_text(d / "report.html", page)
    return d / "report.html"


def _img(path, alt):
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{html.escape(alt)}">'


def _table(head, rows, classes=None):
    out = ["<table><tr>" + "".join(f"<th>{html.escape(h)}</th>" for h in head) + "</tr>"]
    for i, row in enumerate(rows):
        cls = f' class="{classes[i]}"' if classes else ""
        cells = "".join(
            f'<td class="text">{html.escape(v)}</td>'
            if isinstance(v, str)
            else f"<td>{_num(v)}</td>"
            for v in row
        )
        out.append(f"<tr{cls}>{cells}</tr>")
    return "\n".join(out) + "</table>"


def _num(v):
    if v is None:
        return "-"
    if isinstance(v, int):
        return str(v)
    return f"{v:.4g}" if abs(v) < 1e4 else f"{v:.1f}"


def _solution_body(d):
    doc = json.loads((d / "solution.json").read_text(encoding="utf-8"))
    sensors = doc["sensors"]
    counts = {}
    for s in sensors:
        counts[s["status"]] = counts.get(s["status"], 0) + 1
    solver = doc["solver"]
    parts = [
        f"<h1>arraycal solution: {len(sensors)} sensors</h1>",
        f"<p>Method <b>{html.escape(doc['method'])}</b>; solver {html.escape(solver['name'])} "
        f"<b>{html.escape(solver['return_status'])}</b> in {solver['iterations']} iterations; "
        + ", ".join(f"{n} {html.escape(k)}" for k, n in sorted(counts.items()))
        + ". Sigmas are 1-sigma marginals from the posterior covariance (shared parameters "
        "marginalised); <i>weak</i> means solved but above the accuracy target or ambiguous, "
        "<i>unobservable</i> that the data cannot determine the sensor.</p>",
    ]
    if (d / "survey_map.png").is_file():
        parts += ["<h2>Survey map</h2>", _img(d / "survey_map.png", "survey map")]
    head = ["sensor", "status", "x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg"]
    head += ["sigma x", "sigma y", "sigma z", "sigma hdg", "sigma pitch", "sigma roll"]
    head += ["rms_nT", "samples", "note"]
    keys = ["x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg"]
    rows = [
        [s["sensor_id"], s["status"]]
        + [s[k] for k in keys]
        + [s[f"sigma_{k}"] for k in keys]
        + [s["rms_nT"], s["samples"], s.get("note", "")]
        for s in sensors
    ]
    parts += ["<h2>Sensors</h2>", _table(head, rows, [s["status"] for s in sensors])]
    shared = dict(doc["shared"])
    for name, clock in (doc.get("clocks") or {}).items():  # own clocks (solution.json 'clocks')
        for pass_name, c in clock["passes"].items():
            shared[f"clock {name} (pass {pass_name})"] = {
                k: c[k] for k in ("offset_s", "drift_ppm")
            }
    parts += ["<h2>Shared parameters</h2>", _table(*_shared_rows(shared))]
    parts.append("<h2>Model against the recorded field</h2>")
    if (d / FIT_FILE).is_file():
        figures = _draw_fits(d, sensors)
        if len(figures) < len(sensors):
            parts.append(
                f'<p class="note">{len(figures)} of {len(sensors)} sensors: the worst fits '
                "(largest chi-square per degree of freedom) and only sensors with data.</p>"
            )
        parts += [_img(f, f"fit of {f.stem}") for f in figures]
    else:
        parts.append(
            f'<p class="note">No {FIT_FILE} in this directory (every solve writes it; this '
            "one was solved by an older arraycal): solve again to see the fits.</p>"
        )
    parts += ["<h2>Inputs</h2>", _inputs(doc["inputs"])]
    parts += [
        "<h2>Settings</h2>",
        f"<pre>{html.escape(json.dumps(doc['settings'], indent=1))}</pre>",
    ]
    return "\n".join(parts)


def _draw_fits(d, sensors):
    """Draw ``d/fits/<id>.png`` for every sensor in ``d/fits.csv.gz``; returns their paths, in
    sensor order."""
    from .estimate import Fit
    from .plots import save_figure, sensor_fit_figure

    series = read_fit_series(d / FIT_FILE)
    by_id = {s["sensor_id"]: s for s in sensors}
    (d / "fits").mkdir(exist_ok=True)
    paths = []
    for sid in sorted(series):
        s = by_id.get(sid, {})
        fig = sensor_fit_figure(
            [Fit(*f) for f in series[sid]],
            sensor_id=sid,
            status=s.get("status", "?"),
            rms_nT=s.get("rms_nT") if s.get("rms_nT") is not None else float("nan"),
            samples=s.get("samples", 0),
        )
        save_figure(fig, d / "fits" / f"{sid}.png", dpi=80)
        paths.append(d / "fits" / f"{sid}.png")
    return paths


def _shared_rows(shared, prefix=""):
    head = ["parameter", "value", "sigma", "prior sigma", "unit", "determined"]
    rows = []
    for name, v in shared.items():
        if "value" not in v:
            rows += _shared_rows(v, f"{prefix}{name}: ")[1]
            continue
        det = "yes" if v.get("determined", True) else "no: the prior's"
        est = v.get("estimated", False)
        rows.append(
            [
                prefix + name,
                v["value"],
                v.get("sigma") if est else None,
                v.get("prior_sigma"),
                v["unit"],
                det if est else "held at 0",
            ]
        )
    return head, rows


def _inputs(inputs):
    rows = []
    for p in inputs.get("passes", []):
        for name, digest in p["files"].items():
            rows.append([f"{p['path']}/{name}", digest])
    if "layout" in inputs:
        rows.append([inputs["layout"]["path"], inputs["layout"]["sha256"]])
    for path, digest in inputs.items():
        if isinstance(digest, str):
            rows.append([path, digest])
    return _table(["file", "sha256"], rows)


def _plan_body(d):
    doc = json.loads((d / "plan.json").read_text(encoding="utf-8"))
    pred = read_table(d / "predicted.csv")
    plan = read_table(d / "plan.csv")
    miss = doc["missing_target"]
    parts = [
        f"<h1>arraycal {html.escape(doc['kind'])} plan: {doc['lines']} lines</h1>",
        f"<p>{doc['coil_on_length_m']:.0f} m coil-on, {doc['transit_length_m']:.0f} m transit, "
        f"{doc['sailing_time_s'] / 60:.1f} min sailing at "
        f"{doc['survey']['speed_mps']} m/s; target {doc['target']['position_m']} m (3-D) and "
        f"{doc['target']['attitude_deg']} deg on 1-sigma; {len(miss)} of {doc['sensors']} "
        "sensors are predicted to miss it. Predictions are the Cramer-Rao bound of the "
        "estimator's own model and noise figures: what the solve reports when the errors are "
        "those of the noise model.</p>",
    ]
    if (d / "plan_map.png").is_file():
        parts += [_img(d / "plan_map.png", "plan map")]
    cols = list(plan.columns)
    parts += ["<h2>Lines, in sailing order</h2>", _table(cols, _rows(plan, cols))]
    cols = list(pred.columns)
    parts += ["<h2>Predicted accuracy</h2>", _table(cols, _rows(pred, cols))]
    parts += ["<h2>Inputs</h2>", _inputs(doc["inputs"])]
    settings = {"survey": doc["survey"], "settings": doc["settings"], "site": doc["site"]}
    parts += ["<h2>Settings</h2>", f"<pre>{html.escape(json.dumps(settings, indent=1))}</pre>"]
    return "\n".join(parts)


def _rows(table, cols):
    def cell(v):
        try:
            return float(v)
        except ValueError:
            return v

    return [[cell(table.columns[c][i]) for c in cols] for i in range(len(table))]
