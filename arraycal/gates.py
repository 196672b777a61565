"""Goodness of fit: does each sensor's fit look like the noise model says it should?

A fit can converge, with a small sigma, to a wrong answer when the data or the metadata are wrong
(the coil's turns, a stretch of bad navigation, an axis swapped, a monitor in the wrong units):
the misfit is absorbed by the pose. The gates test what is left:

- **chi-square per degree of freedom** of the whitened residuals, per sensor and pass (block)
  and per line (coil-on run) within it, with the weights' covariance (sensor and monitor noise
  plus navigation noise through the model) but without the robust down-weighting. Under the
  noise model each whitened sample is chi-square(3); a block or a line whose mean exceeds
  ``CHI2_BLOCK`` or ``CHI2_LINE`` fails (the thresholds hold the false alarms of clean Monte
  Carlo runs under 1 %: ``benchmarks/gates.py``);
- **a shared parameter at its bound** (the coil moment scale at +-20 %, a heading bias at 10 deg,
  a clock offset at 2 s): the data asked for more than the bound allows, so every fit that shares
  it is biased.

A sensor that fails is ``misfit`` (never ``ok``), with a note saying what the residuals look
like: which lines, and the likely cause where the pattern tells it (``diagnose``): one line off
for every sensor that sees it (navigation on that line), every sensor alike with the residual
following the coil's own field (coil metadata), every sensor with the residual following the
monitor's fluctuation (the monitor), or one sensor alone (its own data: channel order, signs).
"""

from dataclasses import dataclass

import numpy as np

from .frames import world2body_matrix

CHI2_BLOCK = 1.5  # a sensor's whitened chi-square per degree of freedom in a pass
CHI2_LINE = 3.0  # ... on one line (coil-on run) of at least MIN_LINE_SAMPLES samples
MIN_LINE_SAMPLES = 10
LINE_GAP_S = 5.0  # coil-on samples farther apart than this in time are on different lines
SIGNATURE_T = 8.0  # a residual this many standard errors along a signature is that signature's


@dataclass(frozen=True)
class LineFit:
    """One line (coil-on run) of one pass as one sensor saw it."""

    pass_name: str
    line: int  # 1-based, in time order within the pass
    start_s: float
    end_s: float
    samples: int
    chi2_per_dof: float

    @property
    def failed(self):
        return self.samples >= MIN_LINE_SAMPLES and self.chi2_per_dof > CHI2_LINE


@dataclass(frozen=True)
class FitCheck:
    """The gates' verdict on one sensor: its chi-square per degree of freedom per pass, its
    lines, and how much of its residual follows the coil's field and the monitor's fluctuation
    (a regression coefficient, relative, and its t value)."""

    chi2_per_dof: dict  # pass name -> chi-square per degree of freedom
    lines: list  # LineFit
    coil_scale: float
    coil_t: float
    monitor_scale: float
    monitor_t: float

    @property
    def failed_passes(self):
        return [p for p, c in self.chi2_per_dof.items() if c > CHI2_BLOCK]

    @property
    def failed_lines(self):
        return [ln for ln in self.lines if ln.failed]

    @property
    def failed(self):
        return bool(self.failed_passes or self.failed_lines)


def line_index(times_by_pass):
    """Per pass: the start and end times (L, 2) of its lines, from the coil-on sample times of
    all its sensors (``{pass name: [times (n,), ...]}``): runs separated by more than
    ``LINE_GAP_S``."""
    out = {}
    for name, times in times_by_pass.items():
        t = np.unique(np.concatenate(times))
        cut = np.flatnonzero(np.diff(t) > LINE_GAP_S)
        starts = np.concatenate([[t[0]], t[cut + 1]])
        ends = np.concatenate([t[cut], [t[-1]]])
        out[name] = np.column_stack([starts, ends])
    return out


def check_fits(problem, samples, x, weights, *, unhuber):
    """``FitCheck`` per sensor of the solution ``x``, with the non-robust whitening matrices
    of the weights' covariance: ``weights`` (N, 9) times ``unhuber`` (N,)."""
    r = samples.residual(x, weights, unhuber)  # (N, 3) whitened
    w = weights.reshape(-1, 3, 3)
    lines = line_index(
        {
            name: [b.obs.time_s for b in problem.blocks if b.pass_index == j]
            for j, name in enumerate(problem.pass_names)
        }
    )
    unk = problem.unknowns
    checks = []
    for k in range(len(problem.by_sensor)):
        rows_k = problem.block_rows(k)
        blocks = [problem.blocks[i] for i in rows_k]
        pose = x[unk.sensor(k)[:6]]
        c_gs = world2body_matrix(*pose[3:6])
        chi2, fits, parts = {}, [], {}
        num = np.zeros(2)
        den = np.zeros(2)
        total = sum(len(b.obs) for b in blocks)
        for i, b in zip(rows_k, blocks):
            rows = samples.rows(i)
            rb = r[rows]
            e2 = np.sum(rb**2, axis=1)
            # the pose's 6 and the calibration's 6 are shared between the sensor's passes
            dof = max(3 * len(rb) - 12 * len(rb) / total, 1.0)
            name = problem.pass_names[b.pass_index]
            sq, n = parts.get(name, (0.0, 0.0))
            parts[name] = (sq + float(e2.sum()), n + dof)
            chi2[name] = parts[name][0] / parts[name][1]
            edges = lines[name]
            which = np.searchsorted(edges[:, 0], b.obs.time_s, side="right") - 1
            for li in np.unique(which):
                sel = which == li
                fits.append(
                    LineFit(
                        name,
                        int(li) + 1,
                        float(edges[li, 0]),
                        float(edges[li, 1]),
                        int(sel.sum()),
                        float(e2[sel].sum() / (3 * sel.sum())),
                    )
                )
            # signatures: the modelled coil field (the reading) and the monitor's fluctuation
            # in the sensor's axes, whitened like the residual
            wb = w[rows] * unhuber[rows, None, None]
            reading = b.obs.b_nT
            monitor = b.obs.dmon_nT @ c_gs.T
            if b.obs.fluct_nT is not None:
                monitor = monitor + b.obs.fluct_nT
            for m, s in enumerate((reading, monitor)):
                sw = np.einsum("nij,nj->ni", wb, s)
                num[m] += float(np.sum(sw * rb))
                den[m] += float(np.sum(sw * sw))
        scale = np.where(den > 0, num / np.where(den > 0, den, 1.0), 0.0)
        t = np.where(den > 0, num / np.sqrt(np.where(den > 0, den, 1.0)), 0.0)
        checks.append(
            FitCheck(chi2, fits, float(scale[0]), float(t[0]), float(scale[1]), float(t[1]))
        )
    return checks


def at_bound(problem, x, lower, upper):
    """The shared unknowns at (within 0.1 % of the range of) their bounds, as indices."""
    shared = problem.unknowns.shared()
    span = upper[shared] - lower[shared]
    near = (x[shared] - lower[shared] < 1e-3 * span) | (upper[shared] - x[shared] < 1e-3 * span)
    return [int(i) for i in shared[near & problem.free[shared] & (span > 0)]]


def diagnose(checks, sensor_ids):
    """A note per sensor that fails the gates: what its residuals look like and the likely
    cause the pattern across sensors tells."""
    failed = [k for k, c in enumerate(checks) if c.failed]
    if not failed:
        return {}
    every = len(failed) >= max(2, int(np.ceil(0.8 * len(checks))))
    # lines that fail for most of the sensors that saw them well
    seen, bad = {}, {}
    for c in checks:
        for ln in c.lines:
            if ln.samples >= MIN_LINE_SAMPLES:
                key = (ln.pass_name, ln.line)
                seen[key] = seen.get(key, 0) + 1
                bad[key] = bad.get(key, 0) + ln.failed
    common = {key for key in seen if bad[key] >= max(1, 0.5 * seen[key]) and seen[key] >= 1}
    notes = {}
    for k in failed:
        c = checks[k]
        worst = max(c.lines, key=lambda ln: ln.chi2_per_dof) if c.lines else None
        what = ", ".join(f"{p} {v:.3g}" for p, v in c.chi2_per_dof.items())
        text = f"misfit: whitened chi-square per dof {what} (noise model: 1)"
        if worst is not None:
            text += (
                f"; worst line {worst.line} of {worst.pass_name} ({worst.start_s:.1f}-"
                f"{worst.end_s:.1f} s, chi2/dof {worst.chi2_per_dof:.3g})"
            )
        mine = {(ln.pass_name, ln.line) for ln in c.failed_lines}
        good = [ln for ln in c.lines if not ln.failed and ln.samples >= MIN_LINE_SAMPLES]
        if mine and mine <= common and good and len(mine) < len(c.lines):
            lines = ", ".join(f"line {n} of {p}" for p, n in sorted(mine))
            text += (
                f": {lines} misfits for most sensors that see it while their other lines fit:"
                " the navigation (or the coil's current) on that line is likely wrong"
                " (a bad RTK fix, a datum or clock jump)"
            )
        elif every and abs(c.coil_t) > SIGNATURE_T:
            text += (
                f": every sensor misfits alike, the residual following the coil's own field "
                f"({100 * c.coil_scale:+.1f} % of it): the coil's metadata (turns, sides, "
                "current) or the navigation's attitude convention is likely wrong"
            )
        elif every and abs(c.monitor_t) > SIGNATURE_T:
            text += (
                f": every sensor misfits alike, the residual following the monitor's "
                f"fluctuation ({100 * c.monitor_scale:+.1f} % of it): the monitor's units, "
                "frame (ENU?) or clock is likely wrong"
            )
        elif every:
            text += (
                ": every sensor misfits alike: a metadata or navigation error shared by all"
                " (coil, navigation units or frame, monitor)"
            )
        elif len(failed) == 1 and len(checks) >= 3:
            text += (
                ": this sensor alone misfits: its own data (channel order or signs, units, "
                "clock) is likely wrong"
            )
        elif worst is not None and worst.chi2_per_dof > 5 * _median_other(c.lines, worst):
            text += (
                f": line {worst.line} of {worst.pass_name} misfits far more than the others: "
                "the navigation (or the coil's current) on that line is likely wrong"
            )
        notes[sensor_ids[k]] = text + "; the estimate is not to be trusted"
    return notes


def _median_other(lines, worst):
    rest = [ln.chi2_per_dof for ln in lines if ln is not worst and ln.samples >= MIN_LINE_SAMPLES]
    return float(np.median(rest)) if rest else np.inf
