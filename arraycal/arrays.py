"""Synthetic arrays and surveys for scenarios, tests and benchmarks (seeded, reproducible)."""

import numpy as np

# the paper's motion disturbances (section 3.3), for lines of any direction
_ATTITUDE = {
    "heading_sines": [[5.0, 18.0], [1.0, 1.8]],
    "pitch_sines": [[5.0, 18.0], [5.0, 4.5]],
    "roll_sines": [[9.0, 18.0], [9.0, 9.0]],
}


def grid_array(
    nx,
    ny,
    spacing_m=25.0,
    depth_m=(20.0, 40.0),
    *,
    max_tilt_deg=15.0,
    jitter_m=4.0,
    seed=0,
    prefix="A",
):
    """``[[sensors]]`` tables: an nx x ny grid centred on the origin, random depth and attitude."""
    rng = np.random.default_rng(seed)
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing_m
    ys = (np.arange(ny) - (ny - 1) / 2) * spacing_m
    out = []
    for y in ys:
        for x in xs:
            tilt, az = rng.uniform(0, max_tilt_deg), rng.uniform(0, 2 * np.pi)
            out.append(
                {
                    "id": f"{prefix}{len(out) + 1:03d}",
                    "x_m": float(x + rng.uniform(-jitter_m, jitter_m)),
                    "y_m": float(y + rng.uniform(-jitter_m, jitter_m)),
                    "z_m": float(-rng.uniform(*depth_m)),
                    "heading_deg": float(rng.uniform(0, 360)),
                    "pitch_deg": float(tilt * np.cos(az)),
                    "roll_deg": float(tilt * np.sin(az)),
                }
            )
    return out


def line_pass(name, lines, speed_mps=2.0, *, off_s=20.0, start_time_s=0.0):
    """A ``[[passes]]`` table: coil-off background before and after each straight line
    ``(start, end)`` (x, y in m), sailed at ``speed_mps`` (one speed, or one per line) with the
    paper's disturbances."""
    legs = []
    speeds = np.broadcast_to(np.asarray(speed_mps, float), (len(lines),))
    for ((x0, y0), (x1, y1)), speed in zip(lines, speeds):
        sway_axis = 0 if abs(y1 - y0) > abs(x1 - x0) else 1
        legs += [
            {"coil": "off", "duration_s": off_s},
            {
                "coil": "on",
                "start_m": [float(x0), float(y0), 0.0],
                "end_m": [float(x1), float(y1), 0.0],
                "duration_s": float(np.hypot(x1 - x0, y1 - y0) / speed),
                "speed_jitter_mps": 0.1,
                "speed_jitter_interval_s": 0.2,
                "offset_sines": [[sway_axis, 2.0, 72.0], [2, 0.3, 6.0]],
                **_ATTITUDE,
            },
        ]
    legs.append({"coil": "off", "duration_s": off_s})
    return {"name": name, "start_time_s": float(start_time_s), "legs": legs}


def grid_lines(nx, ny, spacing_m=25.0, *, along="y", margin_m=40.0):
    """Straight lines over the columns (``along='y'``, north-south) or rows (``'x'``) of the
    ``grid_array`` of the same size, in alternating directions, extending ``margin_m`` past it."""
    xs = (np.arange(nx) - (nx - 1) / 2) * spacing_m
    ys = (np.arange(ny) - (ny - 1) / 2) * spacing_m
    across, span = (xs, ys) if along == "y" else (ys, xs)
    lo, hi = span.min() - margin_m, span.max() + margin_m
    lines = []
    for k, c in enumerate(across):
        p0, p1 = (lo, hi) if k % 2 == 0 else (hi, lo)
        lines.append(((c, p0), (c, p1)) if along == "y" else ((p0, c), (p1, c)))
    return lines


def sensor_under_diagonals(rng, k, *, half_m=35.0, off_m=8.0, depth_m=(15.0, 45.0), tilt_deg=30.0):
    """A ``[[sensors]]`` table ``R{k}`` near the paper's crossing diagonal tracks (along the
    one through (1, 1) for odd k, the other for even k), within ``off_m`` of it, ``depth_m``
    below, any heading and a tilt up to ``tilt_deg`` in any direction, drawn from ``rng``."""
    s, diag = rng.uniform(-half_m, half_m), 1 if k % 2 else -1
    tilt, az = rng.uniform(0, tilt_deg), rng.uniform(0, 2 * np.pi)
    return {
        "id": f"R{k}",
        "x_m": s + rng.uniform(-off_m, off_m),
        "y_m": diag * s + rng.uniform(-off_m, off_m),
        "z_m": -rng.uniform(*depth_m),
        "heading_deg": rng.uniform(0, 360),
        "pitch_deg": tilt * np.cos(az),
        "roll_deg": tilt * np.sin(az),
    }
