"""Outputs of ``arraycal solve``: solution.csv, then solution.json (written last)."""

import dataclasses
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..geodesy import enu2geodetic
from .atomic import write_text
from .csvfile import write_csv

SOLUTION_FORMAT = "arraycal-solution/1"
POSE = ("x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg")
SIGMA = tuple(f"sigma_{c}" for c in POSE)


def pose_to_file_units(pose):
    """(6,) m/rad -> m/deg."""
    return np.concatenate([pose[:3], np.degrees(pose[3:])])


def cov_to_file_units(cov):
    """(6, 6) in m/rad -> m/deg."""
    d = np.array([1, 1, 1] + [180 / np.pi] * 3)
    return cov * np.outer(d, d)


def sensor_rows(solution, site=None):
    """The solution.csv columns as an ordered dict of arrays; with a ``site`` (geodesy.Site)
    also the WGS84 position (lat_deg, lon_deg, height_m: ellipsoidal) of each sensor."""
    sensors = solution.sensors
    pose = np.array([pose_to_file_units(s.pose) for s in sensors]).reshape(-1, 6)
    sig = np.array([np.sqrt(np.diag(cov_to_file_units(s.cov))) for s in sensors]).reshape(-1, 6)
    cols = {"sensor_id": np.array([s.sensor_id for s in sensors], dtype=object)}
    cols.update({c: pose[:, i] for i, c in enumerate(POSE)})
    cols.update({c: sig[:, i] for i, c in enumerate(SIGMA)})
    cols["rms_nT"] = np.array([s.rms_nT for s in sensors], float)
    cols["samples"] = np.array([s.samples for s in sensors], dtype=object)
    cols["status"] = np.array([s.status for s in sensors], dtype=object)
    if site is not None:
        lat, lon, h = enu2geodetic(site, pose[:, 0], pose[:, 1], pose[:, 2])
        cols.update(
            lat_deg=np.atleast_1d(lat), lon_deg=np.atleast_1d(lon), height_m=np.atleast_1d(h)
        )
    return cols


def file_digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def write_solution(solution, out, inputs, site=None, before_json=None):
    """Write solution.csv and then solution.json into directory ``out``.

    ``inputs`` is a JSON-able description of what was read (paths and hashes); with a ``site``
    both carry the sensors' WGS84 positions too. ``before_json()``, if given, runs between the
    two (the figures: solution.json, written last, says that everything is there).
    """
    out = Path(out)
    rows = sensor_rows(solution, site)
    write_csv(out / "solution.csv", rows)
    if before_json is not None:
        before_json()
    doc = {
        "format": SOLUTION_FORMAT,
        "arraycal_version": __version__,
        "method": solution.settings.method,
        "solver": {
            "name": "ipopt",
            "return_status": solution.return_status,
            "iterations": solution.iterations,
            "converged": solution.converged,
        },
        "settings": dataclasses.asdict(solution.settings),
        "inputs": inputs,
        "shared": solution.shared,
        "navigation_noise": solution.navigation_noise,
        "site": dataclasses.asdict(site) if site is not None else None,
        "sensors": [_sensor_doc(s) for s in solution.sensors],
    }
    if site is not None:
        for doc_s, lat, lon, h in zip(
            doc["sensors"], rows["lat_deg"], rows["lon_deg"], rows["height_m"]
        ):
            doc_s.update(lat_deg=lat, lon_deg=lon, height_m=h)
    write_text(out / "solution.json", json.dumps(json_safe(doc), indent=1) + "\n")


def _sensor_doc(s):
    pose = pose_to_file_units(s.pose)
    cov = cov_to_file_units(s.cov)
    doc = {"sensor_id": s.sensor_id}
    doc.update({c: pose[i] for i, c in enumerate(POSE)})
    doc.update(
        {c: math.sqrt(cov[i, i]) if np.isfinite(cov[i, i]) else None for i, c in enumerate(SIGMA)}
    )
    doc.update(
        {
            "rms_nT": s.rms_nT,
            "samples": s.samples,
            "status": s.status,
            "note": s.note,
            "passes": s.passes,
            "noise_nT": s.noise_nT,
            "downweighted_samples": s.downweighted,
            "chi2_per_dof": s.chi2_per_dof,
            "calibration": {
                "scale_rel": s.calibration[:3],
                "sigma_scale_rel": s.calibration_sigma[:3],
                "nonorth_deg": np.degrees(s.calibration[3:]),
                "sigma_nonorth_deg": np.degrees(s.calibration_sigma[3:]),
                "order_nonorth": ["yx", "zx", "zy"],
            },
            "covariance": {"order": list(POSE), "matrix": cov.tolist()},
            "alternative_minima": [
                {"pose": dict(zip(POSE, pose_to_file_units(p), strict=True)), "delta_chi2": d}
                for p, d in s.alternatives
            ],
        }
    )
    return doc


def json_safe(obj):
    """JSON-safe copy: numpy scalars to Python, NaN/inf to null, tuples to lists."""
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
