"""The peer of ``bench_command.py``: what a user of the paper writes, as a whole program.

Reads the pass directories and the layout with numpy (``np.loadtxt``), subtracts each sensor's
coil-off mean and the monitor's fluctuation, interpolates the navigation to the sensor times,
and fits each sensor on its own with ``scipy.optimize.least_squares`` (Levenberg-Marquardt,
finite-difference Jacobian) on the paper's model (eqs. 1 and 3-10: the rectangular coil's
field, rotated into the sensor's axes, plus the monitor's fluctuation) over all its coil-on
samples, from the layout's position with zero attitude. Writes ``OUT/peer.csv``. Independent of
arraycal (numpy and scipy only).

Run: ``python benchmarks/peer_lm.py pass1 pass2 --array layout.csv --out DIR``.
"""

import argparse
import tomllib
from pathlib import Path

import numpy as np
from scipy.optimize import least_squares

MU0 = 4e-7 * np.pi


def header(path):
    """Column names and the number of lines before the first data row."""
    with open(path) as f:
        for k, line in enumerate(f):
            if line.strip() and not line.lstrip().startswith("#"):
                return [c.strip() for c in line.split(",")], k + 1
    raise ValueError(f"{path}: no header")


def load(path, names, text=None):
    cols, skip = header(path)
    x = np.loadtxt(path, delimiter=",", skiprows=skip, usecols=[cols.index(n) for n in names])
    if text is None:
        return x
    ids = np.loadtxt(path, delimiter=",", skiprows=skip, usecols=cols.index(text), dtype=str)
    return x, ids


def rotation(h, p, r):
    """C_g^b (..., 3, 3) of the paper's eq. 1 (heading, pitch, roll in radians)."""
    ch, sh, cp, sp, cr, sr = np.cos(h), np.sin(h), np.cos(p), np.sin(p), np.cos(r), np.sin(r)
    return np.moveaxis(
        np.array(
            [
                [cr * ch + sr * sp * sh, -cr * sh + sr * sp * ch, -sr * cp],
                [cp * sh, cp * ch, sp],
                [sr * ch - cr * sp * sh, -sr * sh - cr * sp * ch, cr * cp],
            ]
        ),
        (0, 1),
        (-2, -1),
    )


def coil_field(r, a, b, at):
    """Field (N, 3) nT of the rectangular coil (sides a, b m) at coil-frame points r (N, 3)."""
    x0, y0, z0 = r.T
    x1, x2, y1, y2 = x0 - a / 2, x0 + a / 2, y0 - b / 2, y0 + b / 2
    z2 = z0 * z0
    v1, v2, v3, v4 = z2 + x1 * x1, z2 + x2 * x2, z2 + y1 * y1, z2 + y2 * y2
    u1, u2 = np.sqrt(v1 + y1 * y1), np.sqrt(v1 + y2 * y2)
    u3, u4 = np.sqrt(v2 + y1 * y1), np.sqrt(v2 + y2 * y2)
    k = -MU0 * 1e9 / (4 * np.pi) * at
    bx = k * z0 * ((y1 / u1 - y2 / u2) / v1 + (y2 / u4 - y1 / u3) / v2)
    by = k * z0 * ((x1 / u1 - x2 / u3) / v3 + (x2 / u4 - x1 / u2) / v4)
    bz = k * (
        x1 * y2 / u2 * (1 / v1 + 1 / v4)
        + x2 * y1 / u3 * (1 / v2 + 1 / v3)
        - x1 * y1 / u1 * (1 / v1 + 1 / v3)
        - x2 * y2 / u4 * (1 / v2 + 1 / v4)
    )
    return np.stack([bx, by, bz], axis=-1)


def residual(pose, d):
    """Model minus measurement (3 N,) for one sensor: eqs. 9-10."""
    c_s = rotation(*pose[3:])
    r_b = np.einsum("nij,nj->ni", d["cgb"], pose[:3] - d["coil"])
    b_g = np.einsum("nji,nj->ni", d["cgb"], coil_field(r_b, d["a"], d["b"], d["at"]))
    return ((b_g + d["dmon"]) @ c_s.T - d["meas"]).ravel()


def read_pass(d):
    meta = tomllib.loads((d / "pass.toml").read_text())
    coil, lag = meta["coil"], meta.get("timing", {}).get("sensor_lag_s", 0.0)
    nav = load(d / "nav.csv", ["time_s", "x_m", "y_m", "z_m", "heading_deg", "pitch_deg",
                               "roll_deg", "current_A"])  # fmt: skip
    mon = load(d / "monitor.csv", ["time_s", "be_nT", "bn_nT", "bu_nT"])
    x, ids = load(d / "sensors.csv", ["time_s", "bx_nT", "by_nT", "bz_nT"], text="sensor_id")
    nav[:, 4:7] = np.unwrap(np.radians(nav[:, 4:7]), axis=0)
    out = {}
    for sid in np.unique(ids):
        s = x[ids == sid]
        t = s[:, 0] - lag
        k = np.clip(np.searchsorted(nav[:, 0], t, side="right") - 1, 0, len(nav) - 1)
        cur = nav[k, 7]  # the current is held between epochs
        on, off = cur != 0, cur == 0
        m = np.column_stack([np.interp(t, mon[:, 0], mon[:, i]) for i in (1, 2, 3)])
        pose = np.column_stack([np.interp(t[on], nav[:, 0], nav[:, i]) for i in range(1, 7)])
        out[str(sid)] = {
            "coil": pose[:, :3],
            "cgb": rotation(*pose[:, 3:].T),
            "at": coil["turns"] * cur[on],
            "a": coil["side_x_m"],
            "b": coil["side_y_m"],
            "meas": s[on, 1:] - s[off, 1:].mean(axis=0),
            "dmon": m[on] - m[off].mean(axis=0),
        }
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("passes", nargs="+", type=Path)
    ap.add_argument("--array", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args()
    passes = [read_pass(d) for d in args.passes]
    xyz, ids = load(args.array, ["x_m", "y_m", "z_m"], text="sensor_id")
    rows = []
    for sid, p in zip(ids, xyz):
        blocks = [ps[sid] for ps in passes if sid in ps]
        data = {k: np.concatenate([b[k] for b in blocks]) for k in ("coil", "cgb", "at",
                                                                   "meas", "dmon")}  # fmt: skip
        data["a"], data["b"] = blocks[0]["a"], blocks[0]["b"]
        fit = least_squares(
            residual,
            np.concatenate([p, np.zeros(3)]),
            args=(data,),
            method="lm",
            x_scale=[10, 10, 10, 1, 1, 1],
            xtol=1e-10,
            ftol=1e-10,
        )
        rows.append([sid, *fit.x[:3], *np.degrees(fit.x[3:])])
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "peer.csv", "w") as f:
        f.write("sensor_id,x_m,y_m,z_m,heading_deg,pitch_deg,roll_deg\n")
        for r in rows:
            f.write(",".join([r[0], *(repr(float(v)) for v in r[1:])]) + "\n")


if __name__ == "__main__":
    main()
