"""The estimator's unknowns and residuals, built from the one forward model (``arraycal.model``).

Unknowns, in physical units (m, rad, relative, s):

- per sensor (12): pose (x, y, z, heading, pitch, roll), per-axis scale-factor errors (3) and
  non-orthogonality angles (3) of ``model.distort``; the rotation part of the axis distortion is
  the attitude, so the lower-triangular form has no ambiguity with it;
- shared by every sensor: the coil moment scale error ``dk`` (moment = nominal x (1 + dk));
- shared by every sensor of a pass: the navigation attitude biases (heading, pitch, roll;
  recorded = true + bias) and the clock offset ``tau`` (navigation time = lag-corrected sensor
  time + tau, applied to first order with the navigation rates);
- per block (one sensor in one pass): the error ``delta`` (3, nT, sensor axes) of the coil-off
  background subtracted from its readings, the mean of n_off noisy samples: it offsets every
  coil-on sample of the block alike, and its prior is the sensor noise / sqrt(n_off).

The residual of sample i, whitened by the 3x3 matrix W_i (a parameter of the NLP, so that
iteratively reweighted solves reuse one NLP), is::

    r_i = W_i (distort(B_coil,s(pose, nav_i - bias + tau nav_rate_i, (1 + dk) NI)
                       + C_g^s dB_mon,i) + delta - b_i)
"""

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .model import coil_field_sensor, distort, world2sensor

SENSOR_NAMES = (
    "x_m",
    "y_m",
    "z_m",
    "heading",
    "pitch",
    "roll",
    "scale_x",
    "scale_y",
    "scale_z",
    "nonorth_yx",
    "nonorth_zx",
    "nonorth_zy",
)
N_SENSOR = len(SENSOR_NAMES)
PASS_NAMES = ("heading_bias", "pitch_bias", "roll_bias", "time_offset_s")
N_OFFSET = 3  # the block's background error delta (nT, sensor axes)
PAD = 256  # samples per block are padded to a multiple of this
THREADS = 2  # each block's samples are evaluated on this many threads (the machine has 2 cores)
N_BLOCK_SHARED = 1 + len(PASS_NAMES)  # moment scale + the pass's four
N_BLOCK = N_SENSOR + N_BLOCK_SHARED + N_OFFSET  # a block's unknowns: z (20,)
SENSOR_SCALE = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0] + [0.01] * 6)
PASS_SCALE = np.array([0.01, 0.01, 0.01, 0.1])
MOMENT_SCALE = 0.01
OFFSET_SCALE = 0.05


def predicted(q, g, cp, cpr, at, dm, coil, delta=(0.0, 0.0, 0.0)):
    """Model reading (3 components) for sensor unknowns q (12,), block-shared g (5,) = (dk,
    heading/pitch/roll bias, tau), navigation cp (6,), its rate cpr (6,), ampere-turns, monitor
    fluctuation dm (3,), background error delta (3,). Works on casadi symbols and numpy arrays."""
    pose = [q[i] for i in range(6)]
    coil_pose = [cp[i] + g[4] * cpr[i] - (g[i - 2] if i >= 3 else 0) for i in range(6)]
    coil_b = coil_field_sensor(pose, coil_pose, coil, at * (1 + g[0]))
    fluct = world2sensor(pose, [dm[i] for i in range(3)])
    total = [coil_b[i] + fluct[i] for i in range(3)]
    reading = distort(total, scale=(q[6], q[7], q[8]), nonorth=(q[9], q[10], q[11]))
    return [reading[i] + delta[i] for i in range(3)]


@functools.lru_cache(maxsize=16)
def sample_functions(coil):
    """casadi Functions of one sample, of the block unknowns z (20,): the whitened residual; the
    transpose of its Jacobian over z (20 x 3); and d(model)/d(navigation pose) (3 x 6)."""
    z, cp, cpr = ca.SX.sym("z", N_BLOCK), ca.SX.sym("cp", 6), ca.SX.sym("cpr", 6)
    at, dm, b, w = ca.SX.sym("at"), ca.SX.sym("dm", 3), ca.SX.sym("b", 3), ca.SX.sym("w", 9)
    q, g, delta = z[:N_SENSOR], z[N_SENSOR : N_SENSOR + 5], z[N_SENSOR + 5 :]
    pred = ca.vertcat(*predicted(q, g, cp, cpr, at, dm, coil, delta))
    r = ca.mtimes(ca.reshape(w, 3, 3).T, pred - b)
    jac = ca.jacobian(r, z)
    residual = ca.Function("residual", [z, cp, cpr, at, dm, b, w], [r])
    jac_t = ca.Function("jac_t", [z, cp, cpr, at, dm, b, w], [jac.T])
    navjac = ca.Function("navjac", [z, cp, cpr, at, dm], [ca.jacobian(pred, cp)])
    return residual, jac_t, navjac


@dataclass
class Block:
    """The samples of one sensor in one pass, and where its unknowns sit in the vector x."""

    sensor: int
    pass_index: int
    obs: object
    z_index: np.ndarray  # (20,) indices into x: the sensor's 12, dk, the pass's 4, delta (3)

    @property
    def n(self):
        return len(self.obs)

    @property
    def n_pad(self):
        """Samples rounded up to a multiple of PAD: blocks of one padded length share one mapped
        casadi Function (and its derivatives), which keeps building the NLP fast."""
        return -(-self.n // PAD) * PAD

    def data(self):
        """The block's samples as casadi matrices, one column per sample, padded by repeating
        the last sample (made once)."""
        if not hasattr(self, "_data"):
            o = self.obs
            extra = self.n_pad - self.n

            def cols(a):
                a = np.atleast_2d(a.T) if a.ndim > 1 else a[None, :]
                return ca.DM(np.pad(a, ((0, 0), (0, extra)), mode="edge"))

            self._data = (
                cols(o.coil_pose),
                cols(o.coil_rate),
                cols(o.ampere_turns),
                cols(o.dmon_nT),
                cols(o.b_nT),
            )
        return self._data


class Unknowns:
    """Layout of the unknown vector x: K sensor blocks of 12, then dk, then 4 per pass, then
    the background error (3) of each of the ``n_blocks`` blocks."""

    def __init__(self, sensor_ids, pass_names, n_blocks=0):
        self.sensor_ids, self.pass_names = list(sensor_ids), list(pass_names)
        k, p = len(self.sensor_ids), len(self.pass_names)
        self.moment = N_SENSOR * k
        self.offsets = self.moment + 1 + len(PASS_NAMES) * p
        self.n = self.offsets + N_OFFSET * n_blocks
        self.scale = np.concatenate(
            [
                np.tile(SENSOR_SCALE, k),
                [MOMENT_SCALE],
                np.tile(PASS_SCALE, p),
                np.full(N_OFFSET * n_blocks, OFFSET_SCALE),
            ]
        )

    def sensor(self, k):
        return np.arange(N_SENSOR * k, N_SENSOR * (k + 1))

    def passes(self, j):
        start = self.moment + 1 + len(PASS_NAMES) * j
        return np.arange(start, start + len(PASS_NAMES))

    def shared(self):
        """Unknowns shared between sensors: dk and every pass's four."""
        return np.arange(self.moment, self.offsets)

    def offset(self, b):
        return np.arange(self.offsets + N_OFFSET * b, self.offsets + N_OFFSET * (b + 1))

    def block_index(self, k, j, b):
        return np.concatenate([self.sensor(k), [self.moment], self.passes(j), self.offset(b)])


def make_blocks(observations, unknowns):
    sid = {s: k for k, s in enumerate(unknowns.sensor_ids)}
    pid = {p: j for j, p in enumerate(unknowns.pass_names)}
    return [
        Block(
            sid[o.sensor_id],
            pid[o.pass_name],
            o,
            unknowns.block_index(sid[o.sensor_id], pid[o.pass_name], b),
        )
        for b, o in enumerate(observations)
    ]


@functools.lru_cache(maxsize=64)
def _mapped(coil, kind, n):
    """A sample function mapped over n samples (cached: casadi's derivatives of a mapped
    Function are built once per Function, so blocks of one padded length share them)."""
    f = sample_functions(coil)[kind]
    return f.map(n, "thread", THREADS)


def block_residual(block, z, w):
    """Whitened residual (3 n_pad,) of a block as a casadi expression of z (20,) and w (9 n_pad,)
    (padding samples have zero weight, so their residual is zero)."""
    cp, cpr, at, dm, b = block.data()
    r = _mapped(block.obs.coil, 0, block.n_pad)(
        z, cp, cpr, at, dm, b, ca.reshape(w, 9, block.n_pad)
    )
    return ca.vec(r)


def block_normal(block, z, w):
    """Gauss-Newton normal matrix J^T J (20, 20) of a block's whitened residuals.

    The per-sample transposed Jacobians, side by side, form J^T (20 x 3n) directly; one dense
    product then gives J^T J, half the work of summing per-sample 20 x 20 products."""
    cp, cpr, at, dm, b = block.data()
    jt = _mapped(block.obs.coil, 1, block.n_pad)(
        z, cp, cpr, at, dm, b, ca.reshape(w, 9, block.n_pad)
    )
    return ca.mtimes(jt, jt.T)


def navigation_jacobian(block, z):
    """d(model)/d(navigation pose) at z, numpy (n, 3, 6)."""
    cp, cpr, at, dm, _ = block.data()
    j = _mapped(block.obs.coil, 2, block.n_pad)(z, cp, cpr, at, dm)
    return np.asarray(j).reshape(3, block.n_pad, 6).transpose(1, 0, 2)[: block.n]


def navigation_covariance(block, z):
    """Covariance (n, 3, 3) nT^2 of the model reading from the navigation noise of the block's
    pass (``NoiseSpec.nav_variance``), propagated to first order at z."""
    jn = navigation_jacobian(block, z)
    return np.einsum("nij,j,nkj->nik", jn, block.obs.noise.nav_variance(), jn)


def whitening(cov):
    """Whitening matrices (n, 9): W with W cov W^T = I, flattened row by row, for (n, 3, 3)."""
    return np.linalg.inv(np.linalg.cholesky(cov)).reshape(-1, 9)


def block_raw_residual(block, z):
    """Unwhitened residual (n, 3) in nT of a block at numeric z."""
    r = block_residual(block, ca.DM(z), ca.DM(np.tile(np.eye(3).ravel(), block.n_pad)))
    return np.asarray(r).reshape(block.n_pad, 3)[: block.n]


def padded(block, weights):
    """A block's whitening matrices (n, 9) padded with zeros to (n_pad, 9), flattened."""
    out = np.zeros((block.n_pad, 9))
    out[: block.n] = weights
    return out.ravel()
