"""Files of ``arraycal study``: what it reads from a plan directory (plan.csv, plan.json,
predicted.csv and the layout the plan was made from) and what it writes (study.csv per sensor,
study.json last: its presence means the study finished)."""

import dataclasses
import json
from pathlib import Path

import numpy as np

from .. import __version__
from ..data import Layout
from ..errors import InputError
from ..settings import Target
from .atomic import write_text
from .csvfile import read_table, write_csv
from .passdir import read_layout
from .planfile import read_plan
from .solution import file_digest, json_safe

STUDY_FORMAT = "arraycal-study/1"


@dataclasses.dataclass
class PlanDir:
    """An ``arraycal plan`` output directory as the study needs it: the lines (``PlanLine``)
    with their speeds (m/s) and coil-off background (s), the target, the layout the plan was
    made for (a ``Layout``) and the plan's prediction per sensor id: (sigma_position_m,
    sigma_attitude_deg, meets the target)."""

    path: Path
    kind: str
    lines: list
    speeds: np.ndarray
    background_s: float
    target: Target
    layout: Layout
    layout_path: Path
    predicted: dict
    digests: dict


def read_plan_dir(plan_dir, layout_path=None):
    """Read a plan directory. The layout is ``layout_path``, else the one plan.json names as the
    plan's first input (found as written, or beside the plan directory), checked against the
    digest plan.json recorded. Errors name the file."""
    plan_dir = Path(plan_dir)
    doc_path = plan_dir / "plan.json"
    try:
        doc = json.loads(doc_path.read_text(encoding="utf-8"))
        kind, inputs = str(doc["kind"]), dict(doc["inputs"])
        target = Target(float(doc["target"]["position_m"]), float(doc["target"]["attitude_deg"]))
    except FileNotFoundError:
        raise InputError("no plan.json: not an arraycal plan directory", plan_dir) from None
    except (ValueError, KeyError, TypeError) as err:
        msg = f"not an arraycal plan.json ({type(err).__name__}: {err})"
        raise InputError(msg, doc_path) from None
    lines, speeds, background = read_plan(plan_dir / "plan.csv")
    if layout_path is None:
        layout_path = _planned_layout(plan_dir, inputs, doc_path)
    layout = read_layout(layout_path)
    t = read_table(
        plan_dir / "predicted.csv",
        ("sensor_id", "sigma_position_m", "sigma_attitude_deg", "meets_target"),
    )
    predicted = {
        str(sid): (float(sp), float(sa), str(m) == "yes")
        for sid, sp, sa, m in zip(
            t.text("sensor_id"),
            t.number("sigma_position_m", finite=False),
            t.number("sigma_attitude_deg", finite=False),
            t.text("meets_target"),
        )
    }
    missing = [sid for sid in layout.ids if sid not in predicted]
    if missing:
        raise InputError(f"no prediction for sensor(s) {missing} of the layout", t.path)
    files = [plan_dir / n for n in ("plan.csv", "plan.json", "predicted.csv")] + [layout_path]
    return PlanDir(
        path=plan_dir,
        kind=kind,
        lines=lines,
        speeds=speeds,
        background_s=background,
        target=target,
        layout=layout,
        layout_path=Path(layout_path),
        predicted=predicted,
        digests={str(f): file_digest(f) for f in files},
    )


def _planned_layout(plan_dir, inputs, doc_path):
    if not inputs:
        raise InputError("plan.json names no input layout; give the layout (--array)", doc_path)
    written, digest = next(iter(inputs.items()))
    for candidate in (Path(written), plan_dir.parent / Path(written).name):
        if candidate.is_file():
            if file_digest(candidate) != digest:
                raise InputError(
                    f"the layout {candidate} changed since the plan was made (its sha256 "
                    "differs from plan.json's); give the layout (--array)",
                    doc_path,
                )
            return candidate
    raise InputError(f"the plan's layout {written} is not found; give it (--array)", doc_path)


SENSOR_COLUMNS = (
    "sensor_id",
    "predicted_sigma_position_m",
    "predicted_sigma_attitude_deg",
    "predicted_meets",
    "p_meet",
    "p_meet_low",
    "p_meet_high",
    "solved_runs",
    "spread_position_m",
    "spread_attitude_deg",
    "ratio_position",
    "ratio_attitude",
    "mean_sigma_position_m",
    "mean_sigma_attitude_deg",
    "mean_nees",
)


def _row(s, name):
    if name == "predicted_meets":
        return "yes" if s.predicted_meets else "no"
    if name in ("p_meet_low", "p_meet_high"):
        return s.p_meet_interval[name == "p_meet_high"]
    return getattr(s, name)


def write_study_csv(result, path, comments=()):
    """study.csv: one row per sensor (``SENSOR_COLUMNS``; docs in ``arraycal.study``)."""
    cols = {}
    for name in SENSOR_COLUMNS:
        values = [_row(s, name) for s in result.sensors]
        kind = object if name in ("sensor_id", "predicted_meets", "solved_runs") else float
        cols[name] = np.array(values, dtype=kind)
    write_csv(path, cols, list(comments))


def study_doc(result, inputs):
    """study.json's content: the study's inputs, what it found, and every miss with its reason.
    Holds no timing or engine detail, so that the same study gives the same file however it
    was run."""
    return json_safe(
        {
            "format": STUDY_FORMAT,
            "arraycal_version": __version__,
            "inputs": inputs,
            "runs": result.runs,
            "seed": result.seed,
            "fixed_array": result.fixed_array,
            "target": {
                "position_m": result.target.position_m,
                "attitude_deg": result.target.attitude_deg,
            },
            "meets": result.meets_definition,
            "confidence": result.confidence,
            "p_all_meet": result.p_all_meet,
            "p_all_meet_interval": result.p_all_meet_interval,
            "predicted": {
                "sensors": len(result.sensors),
                "sensors_meeting": result.predicted_meeting,
                "all_meet": result.predicted_meeting == len(result.sensors),
            },
            "p_predicted_meet": result.p_predicted_meet,
            "p_predicted_meet_interval": result.p_predicted_meet_interval,
            "sensors": [
                {
                    **{k: _row(s, k) for k in SENSOR_COLUMNS if not k.startswith("p_meet_")},
                    "p_meet_interval": s.p_meet_interval,
                    "status_counts": s.status_counts,
                }
                for s in result.sensors
            ],
            "missed_runs": [{"run": k, "reason": why} for k, why in result.missed_runs],
            "warnings": [{"message": m, "runs": n} for m, n in result.warnings],
        }
    )


def write_study_json(result, path, inputs):
    """Write study.json atomically (the last file of a study)."""
    write_text(path, json.dumps(study_doc(result, inputs), indent=1) + "\n")
