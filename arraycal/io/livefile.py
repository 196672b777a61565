"""live.json (``arraycal watch``): the state of the survey after each update, for the bridge's
page and for any other program (docs/formats.md lists every field)."""

import datetime
import json

import numpy as np

from ..frames import pose_m_deg
from .atomic import write_text
from .solution import json_safe

LIVE_FORMAT = "arraycal-live/1"
POSE = ("x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg")
LOG_ENTRIES = 200  # the last entries of the log that live.json keeps


def utc_now():
    """The time now, UTC, ISO 8601 to the millisecond with a ``Z``."""
    now = datetime.datetime.now(datetime.UTC)
    return now.isoformat(timespec="milliseconds").replace("+00:00", "Z")


def ellipse(cov_xy):
    """The 1-sigma horizontal error ellipse of a (2, 2) east-north covariance (m^2):
    ``semi_major_m``, ``semi_minor_m`` and ``azimuth_deg`` (of the major axis, clockwise from
    north, [0, 180)); None where the covariance is not finite."""
    cov_xy = np.asarray(cov_xy, float)
    if not np.all(np.isfinite(cov_xy)):
        return None
    w, v = np.linalg.eigh(cov_xy)
    e, n = v[:, -1]
    return {
        "semi_major_m": float(np.sqrt(max(w[-1], 0.0))),
        "semi_minor_m": float(np.sqrt(max(w[0], 0.0))),
        "azimuth_deg": float(np.degrees(np.arctan2(e, n)) % 180.0),
    }


def sensor_docs(layout, solution, target):
    """Per layout sensor: its pose, sigma, status, whether it meets ``target``, its ellipse.
    Before a solution (or for a sensor it lacks) the layout's position, status ``pending``."""
    by_id = {} if solution is None else solution.by_id()
    out = []
    for k, sid in enumerate(layout.ids):
        s = by_id.get(sid)
        if s is None:
            pose = pose_m_deg(layout.pose[k])
            doc = {"sensor_id": sid, "status": "pending", "meets_target": False}
            doc.update({c: v for c, v in zip(POSE, pose)})
            doc.update({f"sigma_{c}": None for c in POSE})
            doc.update(sigma_position_m=None, sigma_attitude_deg=None, ellipse=None, note="")
            out.append(doc)
            continue
        pose, sigma = pose_m_deg(s.pose), pose_m_deg(s.sigma)
        doc = {
            "sensor_id": sid,
            "status": s.status,
            "meets_target": bool(
                s.status == "ok" and target.meets(s.sigma_position_m, s.sigma_attitude_deg)
            ),
        }
        doc.update({c: v for c, v in zip(POSE, pose)})
        doc.update({f"sigma_{c}": v for c, v in zip(POSE, sigma)})
        doc.update(
            sigma_position_m=s.sigma_position_m,
            sigma_attitude_deg=s.sigma_attitude_deg,
            ellipse=ellipse(s.cov[:2, :2]),
            note=s.note or "",
        )
        out.append(doc)
    return out


def next_line_doc(line):
    """A ``NextLine`` for live.json (None stays None)."""
    if line is None:
        return None
    return {
        "start_m": list(line.start),
        "end_m": list(line.end),
        "heading_deg": line.heading_deg,
        "length_m": line.length_m,
        "serves": list(line.serves),
        "why": line.why,
        "from_boat": None
        if line.bearing_deg is None
        else {"bearing_deg": line.bearing_deg, "distance_m": line.distance_m},
        "remaining_lines": line.remaining_lines,
        "remaining_s": line.remaining_s,
        "predicted_short": list(line.predicted_short),
    }


def live_doc(
    *,
    pass_dir,
    state,
    layout,
    update,
    target,
    lines,
    boat,
    streams,
    log,
    number,
    final=False,
):
    """The live.json document (a dict): see docs/formats.md. ``update`` an ``Update`` (of
    ``arraycal.nextline``), ``lines`` the lines seen (dicts), ``boat`` a dict or None,
    ``streams`` ``PassFollower.doc``, ``log`` the log's entries (the last LOG_ENTRIES kept),
    ``number`` the update's number (0: before any line)."""
    sol = update.solution
    return json_safe(
        {
            "format": LIVE_FORMAT,
            "time_utc": utc_now(),
            "pass": str(pass_dir),
            "state": state,
            "final": final,
            "update": number,
            "lines_seen": len(lines),
            "lines": lines,
            "boat": boat,
            "target": {"position_m": target.position_m, "attitude_deg": target.attitude_deg},
            "sensors": sensor_docs(layout, sol, target),
            "short": list(update.short),
            "done": bool(update.done),
            "next_line": next_line_doc(update.next_line),
            "why_no_line": update.why_none if update.next_line is None else "",
            "solver": None
            if sol is None
            else {
                "return_status": sol.return_status,
                "iterations": sol.iterations,
                "solve_s": update.solve_s,
                "plan_s": update.plan_s,
            },
            "streams": streams,
            "log": list(log)[-LOG_ENTRIES:],
        }
    )


def write_live(path, doc):
    """Write live.json atomically (a reader never sees half of it)."""
    write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")
