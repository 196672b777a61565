"""``fits.csv.gz`` of a solve: the samples each sensor was fitted to, with the model's field, so
that ``arraycal report DIR`` can draw the fit of each sensor later without the passes.

One row per fitted sample (gzip-compressed CSV, written deterministically: the same solution
gives the same bytes): ``sensor_id, pass, time_s, measured_x_nT, measured_y_nT, measured_z_nT,
modelled_x_nT, modelled_y_nT, modelled_z_nT`` (sensor axes, background removed; times on the
navigation clock, s). Display data: values are rounded to 0.1 pT and 0.1 ms, and a sensor's
pass with more than ``MAX_SAMPLES`` fitted samples keeps every k-th. The ``MOST`` sensors with
the worst fit (largest chi-square per degree of freedom) are kept, all of them for arrays up to
that size.
"""

import csv
import gzip
from pathlib import Path

import numpy as np

from ..errors import InputError
from .atomic import write_atomic

FIT_FILE = "fits.csv.gz"
MOST = 30  # sensors kept (the worst fits)
MAX_SAMPLES = 3000  # per sensor and pass
COLUMNS = (
    "sensor_id",
    "pass",
    "time_s",
    "measured_x_nT",
    "measured_y_nT",
    "measured_z_nT",
    "modelled_x_nT",
    "modelled_y_nT",
    "modelled_z_nT",
)


def fitted_sensors(solution, most=MOST):
    """The sensors of ``solution`` whose fits are kept: the ``most`` worst, by sensor id."""
    fitted = [s for s in solution.sensors if s.fits]
    worst = sorted(fitted, key=lambda s: -np.nan_to_num(s.chi2_per_dof, nan=np.inf))[:most]
    return sorted(worst, key=lambda s: s.sensor_id)


def write_fit_series(solution, out, most=MOST, max_samples=MAX_SAMPLES):
    """Write ``out/fits.csv.gz`` (see the module docstring); returns its path."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    parts = {c: [] for c in COLUMNS[2:]}
    labels, which = [], []  # (sensor, pass) of each run of rows, and each row's run
    for s in fitted_sensors(solution, most):
        for fit in s.fits:
            step = max(1, -(-len(fit.time_s) // max_samples))
            n = len(fit.time_s[::step])
            which.append(np.full(n, len(labels), np.int32))
            labels.append((s.sensor_id, fit.pass_name))
            parts["time_s"].append(np.round(fit.time_s[::step], 4))
            for i, axis in enumerate("xyz"):
                parts[f"measured_{axis}_nT"].append(np.round(fit.measured_nT[::step, i], 4))
                parts[f"modelled_{axis}_nT"].append(np.round(fit.modelled_nT[::step, i], 4))
    which = np.concatenate(which) if which else np.zeros(0, np.int32)
    table = pa.table(
        {
            "sensor_id": pa.DictionaryArray.from_arrays(
                which, pa.array([a for a, _ in labels], pa.string())
            ),
            "pass": pa.DictionaryArray.from_arrays(
                which, pa.array([b for _, b in labels], pa.string())
            ),
            **{c: np.concatenate(v) if v else np.zeros(0) for c, v in parts.items()},
        }
    )
    path = Path(out) / FIT_FILE

    def write(tmp):  # level 1: 5x faster than 6 on a 100-sensor solve's 5.6 MB, 12 % larger
        with (
            open(tmp, "wb") as raw,
            gzip.GzipFile("", "wb", compresslevel=1, fileobj=raw, mtime=0) as gz,
        ):
            gz.write(b"# arraycal solve: fitted samples and the model, for the report\n")
            gz.write((",".join(COLUMNS) + "\n").encode())
            # pyarrow's writer: shortest round-trip floats, 4 times faster than repr and csv
            pacsv.write_csv(table, gz, pacsv.WriteOptions(include_header=False))

    write_atomic(path, write)
    return path


def read_fit_series(path):
    """Read a ``fits.csv.gz``: {sensor_id: [(pass name, time_s (n,), measured_nT (n, 3),
    modelled_nT (n, 3)) per pass, in file order]}, the fields of ``estimate.Fit``. Raises
    InputError naming the file if it is not one."""
    path = Path(path)
    try:
        with gzip.open(path, "rt", encoding="utf-8", newline="") as f:
            rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    except (OSError, EOFError, UnicodeDecodeError) as err:
        raise InputError(f"not a gzip-compressed CSV file ({err})", path) from None
    if not rows or tuple(rows[0]) != COLUMNS:
        raise InputError(f"not an arraycal fit file: the header must be {','.join(COLUMNS)}", path)
    body = rows[1:]
    if not body:
        return {}
    try:
        values = np.array([r[2:] for r in body], float)
    except ValueError as err:
        raise InputError(f"not an arraycal fit file ({err})", path) from None
    keys = [(r[0], r[1]) for r in body]
    out = {}
    start = 0
    for k in range(1, len(keys) + 1):
        if k == len(keys) or keys[k] != keys[start]:
            sid, name = keys[start]
            v = values[start:k]
            out.setdefault(sid, []).append((name, v[:, 0], v[:, 1:4], v[:, 4:7]))
            start = k
    return out
