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

The residual of sample i, whitened by the 3x3 matrix W_i, is::

    r_i = W_i (distort(B_coil,s(pose, nav_i - bias + tau nav_rate_i, (1 + dk) NI)
                       + C_g^s dB_mon,i) + delta - b_i)
"""

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .kernels import Kernels
from .model import coil_field_world, measurement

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
N_BLOCK_SHARED = 1 + len(PASS_NAMES)  # moment scale + the pass's four
N_KEPT = N_SENSOR + N_BLOCK_SHARED  # a block's unknowns other than its background error
N_BLOCK = N_KEPT + N_OFFSET  # a block's unknowns: z (20,)
SENSOR_SCALE = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0] + [0.01] * 6)
PASS_SCALE = np.array([0.01, 0.01, 0.01, 0.1])
MOMENT_SCALE = 0.01
OFFSET_SCALE = 0.05


def predicted(q, g, cp, cpr, *, at, dm, coil, delta=(0.0, 0.0, 0.0)):
    """Model reading (3 components) for sensor unknowns q (12,), block-shared g (5,) = (dk,
    heading/pitch/roll bias, tau), navigation cp (6,), its rate cpr (6,), ampere-turns, monitor
    fluctuation dm (3,), background error delta (3,). Works on casadi symbols and numpy arrays."""
    pose = [q[i] for i in range(6)]
    coil_pose = [cp[i] + g[4] * cpr[i] - (g[i - 2] if i >= 3 else 0) for i in range(6)]
    reading = measurement(
        pose,
        coil_pose,
        coil,
        at * (1 + g[0]),
        field_world=[dm[i] for i in range(3)],
        scale=(q[6], q[7], q[8]),
        nonorth=(q[9], q[10], q[11]),
    )
    return [reading[i] + delta[i] for i in range(3)]


@functools.lru_cache(maxsize=16)
def kernels(coil):
    """The per-sample kernels of ``coil`` (``arraycal.kernels``), of the block unknowns z (20,),
    navigation cp (6,), its rate cpr (6,), ampere-turns, monitor dm (3,), reading b (3,) and, for
    the first two, the whitening matrix w (9, row by row):

    - ``residual``: the whitened residual r (3,);
    - ``linearised``: r and its Jacobian over z (3 x 20, row by row);
    - ``navigation``: the unwhitened residual (model less reading, 3,) and d(model)/d(cp)
      (3 x 6, row by row);
    - ``field``, of a sensor position p (3,) in place of z, the coil position (3,) and attitude
      C_g^b (9, row by row), ampere-turns and dm: the coil field plus the monitor fluctuation in
      geographic axes (3,), for the search (``arraycal.search``; the attitude is given as a
      matrix as the search evaluates each sample at thousands of positions).
    """
    z, cp, cpr = ca.SX.sym("z", N_BLOCK), ca.SX.sym("cp", 6), ca.SX.sym("cpr", 6)
    at, dm, b, w = ca.SX.sym("at"), ca.SX.sym("dm", 3), ca.SX.sym("b", 3), ca.SX.sym("w", 9)
    q, g, delta = z[:N_SENSOR], z[N_SENSOR : N_SENSOR + 5], z[N_SENSOR + 5 :]
    pred = ca.vertcat(*predicted(q, g, cp, cpr, at=at, dm=dm, coil=coil, delta=delta))
    r = ca.mtimes(ca.reshape(w, 3, 3).T, pred - b)
    data = [z, cp, cpr, at, dm, b]
    pos, cpos, cgb = ca.SX.sym("p", 3), ca.SX.sym("cpos", 3), ca.SX.sym("cgb", 9)
    field = ca.vertcat(*coil_field_world(pos, cpos, coil, at, cgb=ca.reshape(cgb, 3, 3).T)) + dm
    # transposed Jacobians: their column-major entries are the Jacobian's, row by row
    return Kernels(
        [
            ca.Function("residual", [*data, w], [r]),
            ca.Function("linearised", [*data, w], [r, ca.jacobian(r, z).T]),
            ca.Function("navigation", data, [pred - b, ca.jacobian(pred, cp).T]),
            ca.Function("field", [pos, cpos, cgb, at, dm], [field]),
        ]
    )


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


class Samples:
    """Every block's samples, a row each, blocks one after another (grouped by coil), with the
    kernels evaluated over all of them at once at the unknowns x (physical units)."""

    def __init__(self, blocks):
        self.blocks = blocks
        coils = list(dict.fromkeys(b.obs.coil for b in blocks))
        order = sorted(range(len(blocks)), key=lambda i: coils.index(blocks[i].obs.coil))
        n = np.array([blocks[i].n for i in order])
        stop = np.cumsum(n)
        self.start, self.stop = np.empty_like(stop), np.empty_like(stop)
        self.start[order], self.stop[order] = stop - n, stop
        self.n = int(stop[-1])
        self.block = np.repeat(order, n)  # each sample's block
        self.z_index = np.array([b.z_index for b in blocks])
        obs = [blocks[i].obs for i in order]
        self.data = [
            np.concatenate([np.reshape(getattr(o, k), (len(o), -1)) for o in obs])
            for k in ("coil_pose", "coil_rate", "ampere_turns", "dmon_nT", "b_nT")
        ]
        self.groups = []  # (kernels, rows) per coil, in row order
        for c in coils:
            mine = [i for i, b in enumerate(blocks) if b.obs.coil == c]
            rows = slice(int(self.start[mine].min()), int(self.stop[mine].max()))
            self.groups.append((kernels(c), rows))

    def rows(self, i):
        return slice(int(self.start[i]), int(self.stop[i]))

    def split(self, a):
        """Per-block pieces of a per-sample array (in block order)."""
        return [a[self.rows(i)] for i in range(len(self.blocks))]

    def _run(self, name, x, *extra):
        """Kernel ``name`` at x over every sample; ``extra`` per-sample inputs after the data."""
        z = np.asarray(x, float)[self.z_index]
        parts = [
            kern.run(name, z, self.block[rows], *(d[rows] for d in (*self.data, *extra)))
            for kern, rows in self.groups
        ]
        return [p[0] if len(p) == 1 else np.concatenate(p) for p in zip(*parts)]

    def residual(self, x, w):
        """Whitened residuals (N, 3); ``w`` (N, 9) the whitening matrices row by row."""
        return self._run("residual", x, w)[0]

    def linearised(self, x, w):
        """Whitened residuals (N, 3) and their Jacobians (N, 3, 20) over the block unknowns."""
        r, j = self._run("linearised", x, w)
        return r, j.reshape(-1, 3, N_BLOCK)

    def navigation(self, x):
        """Unwhitened residuals (N, 3) in nT and d(model)/d(navigation pose) (N, 3, 6)."""
        r, j = self._run("navigation", x)
        return r, j.reshape(-1, 3, 6)

    def raw_residual(self, x):
        """Unwhitened residuals (N, 3) in nT."""
        return self.residual(x, np.tile(np.eye(3).ravel(), (self.n, 1)))

    def normals(self, r, j):
        """Per block: Gauss-Newton normal matrix J^T J (B, 20, 20), gradient J^T r (B, 20) and
        sum of squares (B,) of the whitened residuals ``r`` (N, 3) with Jacobians ``j``."""
        nb = len(self.blocks)
        h, g, sq = np.empty((nb, N_BLOCK, N_BLOCK)), np.empty((nb, N_BLOCK)), np.empty(nb)
        for i in range(nb):
            rows = self.rows(i)
            jb, rb = j[rows].reshape(-1, N_BLOCK), r[rows].ravel()
            h[i], g[i], sq[i] = jb.T @ jb, jb.T @ rb, rb @ rb
        return h, g, sq


def navigation_covariance(jn, nav_variance):
    """Covariance (n, 3, 3) nT^2 of the model reading from navigation noise of variances
    ``nav_variance`` ((6,) or per sample (n, 6)), propagated to first order by the Jacobians
    ``jn`` (n, 3, 6)."""
    # batched matmul: several times faster than the same product by einsum
    return (jn * np.asarray(nav_variance)[..., None, :]) @ np.swapaxes(jn, -1, -2)


def whitening(cov):
    """Whitening matrices (n, 9): W with W cov W^T = I, flattened row by row, for (n, 3, 3)."""
    return np.linalg.inv(np.linalg.cholesky(cov)).reshape(-1, 9)
