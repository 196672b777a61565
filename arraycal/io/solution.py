"""Outputs of ``arraycal solve``: solution.csv, then solution.json (written last)."""

import dataclasses
import functools
import hashlib
import json
import math
from pathlib import Path

import numpy as np

from .. import __version__
from ..frames import cov_m_deg, pose_m_deg
from ..geodesy import enu2geodetic, geodetic2projected
from .atomic import write_text
from .csvfile import write_csv

SOLUTION_FORMAT = "arraycal-solution/1"
POSE = ("x_m", "y_m", "z_m", "heading_deg", "pitch_deg", "roll_deg")
SIGMA = tuple(f"sigma_{c}" for c in POSE)


def sensor_rows(solution, site=None):
    """The solution.csv columns as an ordered dict of arrays; with a ``site`` (geodesy.Site)
    also the WGS84 position (lat_deg, lon_deg, height_m: ellipsoidal) of each sensor, and with
    its ``crs`` the projected easting_m, northing_m."""
    sensors = solution.sensors
    pose = np.array([pose_m_deg(s.pose) for s in sensors]).reshape(-1, 6)
    sig = np.array([np.sqrt(np.diag(cov_m_deg(s.cov))) for s in sensors]).reshape(-1, 6)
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
        if site.crs is not None:
            e, n = geodetic2projected(site.crs, lat, lon)
            cols.update(easting_m=np.atleast_1d(e), northing_m=np.atleast_1d(n))
    return cols


def file_digest(path):
    """The sha256 of the file at ``path`` (hex), read in pieces; computed once per process for
    a file unchanged since (same size and modification time)."""
    path = Path(path).resolve()
    st = path.stat()
    return _digest(path, st.st_size, st.st_mtime_ns)


@functools.lru_cache(maxsize=256)
def _digest(path, size, mtime_ns):
    with open(path, "rb") as f:
        return hashlib.file_digest(f, "sha256").hexdigest()


def write_solution(solution, out, inputs, *, site=None, before_json=None):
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
        "shared": shared_doc(solution),
        "clocks": clocks_doc(solution),
        "navigation_noise": {
            p.pass_name: _navigation_doc(p.navigation_noise)
            for p in solution.passes
            if p.navigation_noise is not None
        },
        "fluctuation": {
            p.pass_name: fluctuation_doc(p.fluctuation)
            for p in solution.passes
            if p.fluctuation is not None
        },
        "site": site_doc(site),
        "sensors": [_sensor_doc(s) for s in solution.sensors],
    }
    if site is not None:
        for doc_s, lat, lon, h in zip(
            doc["sensors"], rows["lat_deg"], rows["lon_deg"], rows["height_m"]
        ):
            doc_s.update(lat_deg=lat, lon_deg=lon, height_m=h)
    write_text(out / "solution.json", json.dumps(json_safe(doc), indent=1) + "\n")


def site_doc(site):
    """A ``geodesy.Site`` as the output files write it (its CRS only where it has one)."""
    if site is None:
        return None
    doc = dataclasses.asdict(site)
    if doc.get("crs") is None:
        doc.pop("crs", None)
    return doc


def parameter_doc(p):
    """One ``SharedParameter`` as solution.json writes it."""
    if not p.estimated:
        return {"value": 0.0, "unit": p.unit, "estimated": False}
    doc = {
        "value": p.value,
        "sigma": p.sigma,
        "prior_sigma": p.prior_sigma,
        "unit": p.unit,
        "estimated": True,
        "determined": p.determined,
    }
    if p.at_bound:
        doc["at_bound"] = True
    if p.note:
        doc["note"] = p.note
    if p.applied_by_reinterpolation is not None:
        doc[f"applied_by_reinterpolation_{p.unit}"] = p.applied_by_reinterpolation
    return doc


def shared_doc(solution):
    """solution.json's ``shared``: the moment scale error, and per pass its biases and clock
    offset (``"pass NAME"``: the file format's keys)."""
    out = {}
    if solution.moment_scale is not None:
        out["moment_scale_error"] = parameter_doc(solution.moment_scale)
    for p in solution.passes:
        out[f"pass {p.pass_name}"] = {
            "heading_bias_deg": parameter_doc(p.heading_bias),
            "pitch_bias_deg": parameter_doc(p.pitch_bias),
            "roll_bias_deg": parameter_doc(p.roll_bias),
            "time_offset_s": parameter_doc(p.time_offset),
        }
    return out


def fluctuation_doc(pf):
    """A pass's geomagnetic fluctuation as solution.json writes it: where it came from, its
    1-sigma, and the monitor's transfer (lag, gain per axis, 3 x 3 where determined)."""
    doc = {"source": pf.source, "sigma_nT": pf.noise_nT, "note": pf.note}
    t = pf.transfer
    if t is not None:
        doc["monitor"] = {
            "lag_s": {
                "value": t.lag_s,
                "sigma": t.lag_sigma_s,
                "prior": t.prior.lag_s,
                "prior_sigma": t.prior.lag_sigma_s,
                "determined": t.lag_determined,
            },
            "gain": {
                "value": t.gain,
                "sigma": t.gain_sigma,
                "prior": t.prior.gain,
                "prior_sigma": t.prior.gain_sigma,
                "determined": t.gain_determined,
                "order": ["east", "north", "up"],
            },
            "matrix": t.matrix,
            "misfit_nT": t.misfit_nT,
        }
    return doc


def clocks_doc(solution):
    """solution.json's ``clocks``: per own clock (a sensor on its own clock, or a clock group),
    its sensors and, per pass, its offset and drift at its reference time."""
    out = {}
    for c in solution.clocks:
        entry = out.setdefault(c.clock, {"sensors": list(c.sensors), "passes": {}})
        entry["passes"][c.pass_name] = {
            "reference_time_s": c.reference_time_s,
            "offset_s": parameter_doc(c.offset),
            "drift_ppm": parameter_doc(c.drift),
        }
    return out


def _navigation_doc(n):
    def source(estimated):
        return "estimated from the residuals" if estimated else "pass.toml"

    return {
        "position_m": n.position_m,
        "heading_deg": n.heading_deg,
        "attitude_deg": n.attitude_deg,
        "position_source": source(n.position_estimated),
        "attitude_source": source(n.attitude_estimated),
    }


def _sensor_doc(s):
    pose = pose_m_deg(s.pose)
    cov = cov_m_deg(s.cov)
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
                {"pose": dict(zip(POSE, pose_m_deg(p), strict=True)), "delta_chi2": d}
                for p, d in s.alternatives
            ],
        }
    )
    if s.movement is not None:
        doc["movement_test"] = {
            "statistic": s.movement.statistic,
            "dof": s.movement.dof,
            "p_value": s.movement.p_value,
            "moved": s.movement.moved,
        }
    if s.pass_poses:
        doc["poses_by_pass"] = [
            {
                "pass": name,
                **dict(zip(POSE, pose_m_deg(pose), strict=True)),
                **{
                    c: math.sqrt(v) if np.isfinite(v) else None
                    for c, v in zip(SIGMA, np.diag(cov_m_deg(cov)), strict=True)
                },
                "status": status,
            }
            for name, pose, cov, status in s.pass_poses
        ]
    if s.backgrounds:
        doc["background_drift"] = [
            {
                "pass": name,
                "rate_nT_per_h": d.rate_nT_per_h,
                "max_departure_nT": d.max_departure_nT,
                "windows": d.windows,
                "between_windows_nT": d.bridge_nT,
                "followed": d.followable,
            }
            for name, d in s.backgrounds
        ]
    if s.status == "misfit" and s.fit is not None:
        doc["fit"] = {
            "chi2_per_dof": s.fit.chi2_per_dof,
            "lines": [dataclasses.asdict(ln) for ln in s.fit.lines],
            "coil_field_share": s.fit.coil_scale,
            "monitor_share": s.fit.monitor_scale,
        }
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
