"""Did a sensor move between passes? A test of each sensor's pose, pass by pass, against the
joint pose.

At the joint solution, each pass's data alone would move the sensor's pose by one Gauss-Newton
step ``d_j = -I_j^-1 g_j``, with ``I_j`` the pass's information on the pose and ``g_j`` its
gradient, both with the sensor's self-calibration and the block's background error marginalised
(their priors included), and its own clock's offset and drift where it logs on a clock of its
own (they belong to its data alone), and the shared parameters (moment scale, the pass's biases
and clock offset, a clock group's) held at the joint estimate, which the sensors that share them
determine together. For a
sensor that stayed put the spread of the per-pass poses about their combination::

    T = sum_j (d_j - d)^T I_j (d_j - d),   d = (sum_j I_j)^-1 sum_j I_j d_j

is chi-square with 6 (P - 1) degrees of freedom (P passes), divided by the sensor's variance
factor where its fit is worse than the noise model. Above the ``1 - FALSE_ALARM`` point the
sensor moved: it is solved again with one pose per pass (``arraycal.estimate``).
"""

from dataclasses import dataclass

import numpy as np

from .nlp import N_SENSOR, TAU, kept

FALSE_ALARM = 1e-3  # per sensor with two or more passes


def _nuisance(width, own_clock):
    """A block's unknowns marginalised in the test: calibration (6) and background error (3),
    and an own clock's offset (and drift)."""
    clock = np.arange(TAU, kept(width)) if own_clock else []
    return np.r_[6:N_SENSOR, clock, kept(width) : width].astype(int)


@dataclass(frozen=True)
class Movement:
    """One sensor's test: the statistic, its degrees of freedom and p-value, and the pose change
    (6,) m/rad of each pass from the first (by pass name)."""

    statistic: float
    dof: int
    p_value: float
    change: dict

    @property
    def moved(self):
        return self.p_value < FALSE_ALARM


def chi2_sf_even(x, dof):
    """P(X > x) for X chi-square with an even number ``dof`` of degrees of freedom, in closed
    form: exp(-x/2) sum_{i < dof/2} (x/2)^i / i! (no scipy.stats import: a second of start-up)."""
    half, term, total = x / 2.0, 1.0, 1.0
    for i in range(1, dof // 2):
        term *= half / i
        total += term
    return float(np.exp(-half) * total)


def movement_tests(problem, normals, gradients, variance_factor):
    """``Movement`` per sensor (None for a sensor seen in one pass): ``normals`` (B, 20, 20)
    and ``gradients`` (B, 20) of every block's whitened residuals at the joint solution,
    ``variance_factor`` (K,) each sensor's (at least 1)."""
    prior = np.where(np.isfinite(problem.sigma), 1.0 / np.square(problem.sigma), 0.0)
    members = {}  # own clock -> the sensors on it
    for b in problem.blocks:
        if b.clock is not None:
            members.setdefault(b.clock, set()).add(b.sensor)
    out = []
    for k in range(len(problem.by_sensor)):
        by_pass = {}
        for i in problem.block_rows(k):
            b = problem.blocks[i]
            h, g = normals[i], gradients[i]
            z = b.z_index
            nuis = _nuisance(len(z), b.clock is not None and len(members[b.clock]) == 1)
            nuis = nuis[problem.free[z[nuis]]]
            hnn = h[np.ix_(nuis, nuis)] + np.diag(prior[z[nuis]])
            hpn = h[:6, nuis]
            info = h[:6, :6] - hpn @ np.linalg.solve(hnn, hpn.T)
            grad = g[:6] - hpn @ np.linalg.solve(hnn, g[nuis])
            name = problem.pass_names[b.pass_index]
            old = by_pass.get(name, (0.0, 0.0))
            by_pass[name] = (old[0] + info, old[1] + grad)
        if len(by_pass) < 2:
            out.append(None)
            continue
        infos = [v[0] for v in by_pass.values()]
        steps = [-np.linalg.solve(i, g) for i, g in by_pass.values()]
        mean = np.linalg.solve(sum(infos), sum(i @ d for i, d in zip(infos, steps)))
        t = sum(float((d - mean) @ i @ (d - mean)) for i, d in zip(infos, steps))
        t /= max(float(variance_factor[k]), 1.0)
        dof = 6 * (len(by_pass) - 1)
        first = steps[0]
        out.append(
            Movement(
                statistic=t,
                dof=dof,
                p_value=chi2_sf_even(t, dof),
                change={name: d - first for name, d in zip(by_pass, steps)},
            )
        )
    return out
