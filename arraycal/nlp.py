"""The estimator's unknowns and residuals, built from the one forward model (``arraycal.model``).

Unknowns, in physical units (m, rad, relative, s):

- per sensor (12): pose (x, y, z, heading, pitch, roll), per-axis scale-factor errors (3) and
  non-orthogonality angles (3) of ``model.distort``; the rotation part of the axis distortion is
  the attitude, so the lower-triangular form has no ambiguity with it;
- shared by every sensor: the coil moment scale error ``dk`` (moment = nominal x (1 + dk));
- shared by every sensor of a pass: the navigation attitude biases (heading, pitch, roll;
  recorded = true + bias) and the clock offset ``tau`` (navigation time = lag-corrected sensor
  time + tau, applied to first order with the navigation rates);
- per own clock (a sensor logging on its own clock, or a group of sensors sharing one: the
  layout's ``clock`` column) and pass: its offset ``tau_c`` (s), in place of the pass's tau for
  its sensors, and its drift ``d_c`` (relative; navigation time = lag-corrected sensor time t +
  tau_c + d_c (t - t_ref), t_ref the mean time of the clock's samples in the pass);
- per block (one sensor in one pass): the error ``delta`` (3, nT, sensor axes) of the coil-off
  background subtracted from its readings, the mean of n_off noisy samples: it offsets every
  coil-on sample of the block alike, and its prior is the sensor noise / sqrt(n_off).

The residual of sample i, whitened by the 3x3 matrix W_i, is::

    r_i = W_i (distort(B_coil,s(pose, nav_i - bias + tau_i nav_rate_i, (1 + dk) NI)
                       + C_g^s dB_mon,i) + delta - b_i)

with tau_i = tau for a sensor on the navigation's clock, tau_c + d_c (t_i - t_ref) on an own
clock. On an own clock the monitor's fluctuation is subtracted outside ``distort``:
distort(B_coil,s) + C_g^s dB_mon,i (its scale and non-orthogonality errors on a fluctuation of
nanotesla are far below the noise). An own clock is found from its sensors' data alone, to a
few milliseconds, and its monitor fluctuation, interpolated at times that far off, would be
seen attenuated: inside ``distort`` it would pass for a scale-factor error of the sensor, which
the coil moment, shared by every sensor, would take up.

A block's unknowns z (``Block.z_index``) are 20: the sensor's 12, dk, the pass's three biases,
the clock offset (the pass's tau or the block's own clock's), the background error (3). Where a
problem has own clocks, every block has 21 (``N_BLOCK_CLOCK``): the drift after the clock offset
(a fixed zero for blocks on the navigation's clock), and the kernels take each sample's
t_i - t_ref and whether it is on an own clock (0 and 0 on the navigation's clock) as further
inputs.
"""

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from .kernels import Kernels
from .model import coil_field_world, measurement, world2sensor
from .views import consecutive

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
N_BLOCK_CLOCK = N_BLOCK + 1  # ... with an own clock's drift after the clock offset: z (21,)
TAU = N_SENSOR + 4  # z's clock offset (the pass's, or the block's own clock's)
DRIFT = TAU + 1  # z's clock drift, where z has N_BLOCK_CLOCK entries
SENSOR_SCALE = np.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0] + [0.01] * 6)
PASS_SCALE = np.array([0.01, 0.01, 0.01, 0.1])
MOMENT_SCALE = 0.01
OFFSET_SCALE = 0.05
CLOCK_SCALE = np.array([0.1, 1e-5])  # an own clock's offset (s) and drift (relative)
CLOCK_NAMES = ("offset_s", "drift")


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


def kept(width):
    """How many of a block's ``width`` unknowns are other than its background error."""
    return width - N_OFFSET


@functools.lru_cache(maxsize=16)
def kernels(coil, width=N_BLOCK):
    """The per-sample kernels of ``coil`` (``arraycal.kernels``), of the block unknowns z (20,),
    navigation cp (6,), its rate cpr (6,), ampere-turns, monitor dm (3,), reading b (3,) (with
    ``width`` N_BLOCK_CLOCK: z (21,), and after b the sample's clock time from the reference dt
    (s), whether it is on an own clock, own (1 or 0), and the monitor's rate there dmr (3,
    nT/s; zeros where not used)) and, for the first two, the whitening matrix w (9, row by
    row):

    - ``residual``: the whitened residual r (3,);
    - ``linearised``: r and its Jacobian over z (3 x width, row by row);
    - ``navigation``: the unwhitened residual (model less reading, 3,) and d(model)/d(cp)
      (3 x 6, row by row);
    - ``noise``, after b (and the clock's inputs) the variances v (7,) of the navigation
      (6, cp's order) and of the sensor (nT^2): the unwhitened residual (3,), the traces of the
      navigation noise's covariance through the model (position part, attitude part: 2,), the
      whitening matrix W of that covariance plus the sensor's (9, row by row, lower
      triangular: ``weighting.reading_whitening``'s) and the norm of the whitened residual (1,);
    - ``field``, of a sensor position p (3,) in place of z, the coil position (3,) and attitude
      C_g^b (9, row by row), ampere-turns and dm: the coil field plus the monitor fluctuation in
      geographic axes (3,), for the search (``arraycal.search``; the attitude is given as a
      matrix as the search evaluates each sample at thousands of positions).
    """
    if width not in (N_BLOCK, N_BLOCK_CLOCK):
        raise ValueError(f"a block has {N_BLOCK} or {N_BLOCK_CLOCK} unknowns, not {width}")
    z, cp, cpr = ca.SX.sym("z", width), ca.SX.sym("cp", 6), ca.SX.sym("cpr", 6)
    at, dm, b, w = ca.SX.sym("at"), ca.SX.sym("dm", 3), ca.SX.sym("b", 3), ca.SX.sym("w", 9)
    q, g, delta = z[:N_SENSOR], z[N_SENSOR : N_SENSOR + 5], z[kept(width) :]
    data = [z, cp, cpr, at, dm, b]
    if width == N_BLOCK_CLOCK:
        dt, own, dmr = ca.SX.sym("dt"), ca.SX.sym("own"), ca.SX.sym("dmr", 3)
        g = ca.vertcat(g[:4], g[4] + z[DRIFT] * dt)
        data += [dt, own, dmr]
        # on an own clock (own = 1) the fluctuation is subtracted outside distort, at the
        # corrected time to first order
        inside = predicted(q, g, cp, cpr, at=at, dm=dm * (1 - own), coil=coil, delta=delta)
        at_clock = [own * (dm[i] + g[4] * dmr[i]) for i in range(3)]
        outside = world2sensor([q[i] for i in range(6)], at_clock)
        pred = ca.vertcat(*[inside[i] + outside[i] for i in range(3)])
    else:
        pred = ca.vertcat(*predicted(q, g, cp, cpr, at=at, dm=dm, coil=coil, delta=delta))
    r = ca.mtimes(ca.reshape(w, 3, 3).T, pred - b)
    v = ca.SX.sym("v", 7)
    jn = ca.jacobian(pred, cp)
    parts = [
        ca.mtimes(jn[:, c] * ca.repmat(v[c].T, 3, 1), jn[:, c].T) for c in (range(3), range(3, 6))
    ]
    cov = parts[0] + parts[1] + v[6] * ca.SX.eye(3)
    wl = inverse_cholesky([cov[i, j] for i, j in LOWER], ca.sqrt)
    wm = ca.SX.zeros(3, 3)
    for (i, j), entry in zip(LOWER, wl):
        wm[i, j] = entry
    noise = [pred - b, ca.vertcat(ca.trace(parts[0]), ca.trace(parts[1])), ca.vec(wm.T)]
    noise.append(ca.norm_2(ca.mtimes(wm, pred - b)))
    pos, cpos, cgb = ca.SX.sym("p", 3), ca.SX.sym("cpos", 3), ca.SX.sym("cgb", 9)
    field = ca.vertcat(*coil_field_world(pos, cpos, coil, at, cgb=ca.reshape(cgb, 3, 3).T)) + dm
    # transposed Jacobians: their column-major entries are the Jacobian's, row by row
    return Kernels(
        [
            ca.Function("residual", [*data, w], [r]),
            ca.Function("linearised", [*data, w], [r, ca.jacobian(r, z).T]),
            ca.Function("navigation", data, [pred - b, jn.T]),
            ca.Function("noise", [*data, v], noise),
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
    clock: int | None = None  # its own clock's index (``Unknowns.clock``); None: the pass's
    t_ref: float = 0.0  # own clock: the reference time (s) of its drift

    @property
    def n(self):
        return len(self.obs)


class Unknowns:
    """Layout of the unknown vector x: K sensor blocks of 12, then dk, then 4 per pass, then
    2 per own clock and pass (``clocks``: (clock name, pass index) pairs; offset, drift), then,
    where ``width`` is N_BLOCK_CLOCK, one unknown held at zero (the drift of the blocks on the
    navigation's clock), then the background error (3) of each of the ``n_blocks`` blocks."""

    def __init__(self, sensor_ids, pass_names, n_blocks=0, *, clocks=(), width=N_BLOCK):
        self.sensor_ids, self.pass_names = list(sensor_ids), list(pass_names)
        self.clocks, self.width = list(clocks), width
        k, p, c = len(self.sensor_ids), len(self.pass_names), len(self.clocks)
        self.moment = N_SENSOR * k
        self.clock_start = self.moment + 1 + len(PASS_NAMES) * p
        self.no_drift = self.clock_start + len(CLOCK_NAMES) * c  # width 21 only
        self.offsets = self.no_drift + (width == N_BLOCK_CLOCK)
        self.n = self.offsets + N_OFFSET * n_blocks
        self.scale = np.concatenate(
            [
                np.tile(SENSOR_SCALE, k),
                [MOMENT_SCALE],
                np.tile(PASS_SCALE, p),
                np.tile(CLOCK_SCALE, c),
                [CLOCK_SCALE[1]] * (width == N_BLOCK_CLOCK),
                np.full(N_OFFSET * n_blocks, OFFSET_SCALE),
            ]
        )

    def sensor(self, k):
        return np.arange(N_SENSOR * k, N_SENSOR * (k + 1))

    def passes(self, j):
        start = self.moment + 1 + len(PASS_NAMES) * j
        return np.arange(start, start + len(PASS_NAMES))

    def clock(self, c):
        """Own clock c's offset and drift (of one pass: ``clocks[c]``); with ``width`` N_BLOCK
        the drift is in no block's z (held at zero)."""
        start = self.clock_start + len(CLOCK_NAMES) * c
        return np.arange(start, start + len(CLOCK_NAMES))

    def shared(self):
        """Unknowns shared between sensors (or blocks): dk, every pass's four, every own
        clock's two (and the zero drift)."""
        return np.arange(self.moment, self.offsets)

    def offset(self, b):
        return np.arange(self.offsets + N_OFFSET * b, self.offsets + N_OFFSET * (b + 1))

    def block_index(self, k, j, b, clock=None):
        """Block b's z (sensor k in pass j; on own clock ``clock``, else the pass's)."""
        tau = self.passes(j)
        if clock is not None:
            tau = np.r_[tau[:3], self.clock(clock)[: self.width - N_BLOCK + 1]]
        elif self.width == N_BLOCK_CLOCK:
            tau = np.r_[tau, self.no_drift]
        return np.concatenate([self.sensor(k), [self.moment], tau, self.offset(b)])


def make_blocks(observations, unknowns, clock_of=None, t_ref=None):
    """One ``Block`` per observations; ``clock_of`` maps a sensor id to its own clock's name
    (absent: the navigation's clock), ``t_ref`` an (own clock, pass) index to its reference
    time (s)."""
    sid = {s: k for k, s in enumerate(unknowns.sensor_ids)}
    pid = {p: j for j, p in enumerate(unknowns.pass_names)}
    cid = {key: c for c, key in enumerate(unknowns.clocks)}
    out = []
    for b, o in enumerate(observations):
        k, j = sid[o.sensor_id], pid[o.pass_name]
        name = (clock_of or {}).get(o.sensor_id)
        c = None if name is None else cid[(name, j)]
        ref = 0.0 if c is None else float((t_ref or {})[c])
        out.append(Block(k, j, o, unknowns.block_index(k, j, b, c), c, ref))
    return out


CHUNK_ROWS = 1 << 15  # samples linearised at once by ``Samples.linearised_normals``


# the observations' arrays that the kernels read, in ``Samples.data``'s order
DATA_FIELDS = ("coil_pose", "coil_rate", "ampere_turns", "dmon_nT", "b_nT")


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
        self.width = self.z_index.shape[1]  # N_BLOCK, or N_BLOCK_CLOCK with own clocks
        obs = [blocks[i].obs for i in order]
        self.data = [
            _joined([np.reshape(getattr(o, k), (len(o), -1)) for o in obs]) for k in DATA_FIELDS
        ]
        if self.width == N_BLOCK_CLOCK:  # time from the clock's reference; on an own clock?
            mine = [blocks[i] for i in order]
            dt = [b.obs.time_s - b.t_ref if b.clock is not None else np.zeros(b.n) for b in mine]
            own = [np.full(b.n, float(b.clock is not None)) for b in mine]
            rate = [
                b.obs.dmon_rate
                if b.clock is not None and b.obs.dmon_rate is not None
                else np.zeros((b.n, 3))
                for b in mine
            ]
            self.data += [np.concatenate(dt)[:, None], np.concatenate(own)[:, None]]
            self.data.append(np.concatenate(rate))
        self.groups = []  # (kernels, rows) per coil, in row order
        self.chunks = []  # (kernels, rows, blocks): whole blocks, about CHUNK_ROWS rows each
        for c in coils:
            mine = [i for i, b in enumerate(blocks) if b.obs.coil == c]
            rows = slice(int(self.start[mine].min()), int(self.stop[mine].max()))
            kern = kernels(c, self.width)
            self.groups.append((kern, rows))
            order, part = sorted(mine, key=lambda i: self.start[i]), []
            for i in order:
                part.append(i)
                if self.stop[i] - self.start[part[0]] >= CHUNK_ROWS or i == order[-1]:
                    first = int(self.start[part[0]])
                    self.chunks.append((kern, slice(first, int(self.stop[i])), part))
                    part = []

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

    def _by_chunk(self, name, x, widths, extra):
        """Kernel ``name`` at x a chunk of blocks at a time (``chunks``) into arrays (N, width)
        of the outputs' ``widths``; ``extra(rows, block)`` a chunk's per-sample inputs after the
        data (made for a chunk only: no further (N, 9) beside the solve's)."""
        z = np.asarray(x, float)[self.z_index]
        out = [np.empty((self.n, m)) for m in widths]
        for kern, rows, _ in self.chunks:
            block = self.block[rows]
            data = (d[rows] for d in self.data)
            for o, part in zip(out, kern.run(name, z, block, *data, *extra(rows, block))):
                o[rows] = part
        return out

    def residual(self, x, w, scale=None):
        """Whitened residuals (N, 3); ``w`` (N, 9) the whitening matrices row by row, each
        times ``scale`` (N,) where given."""

        def whitening(rows, _):
            return [w[rows] if scale is None else w[rows] * scale[rows, None]]

        return self._by_chunk("residual", x, (3,), whitening)[0]

    def linearised(self, x, w):
        """Whitened residuals (N, 3) and their Jacobians (N, 3, 20) over the block unknowns
        ((N, 3, 21) where the blocks have a drift)."""
        r, j = self._run("linearised", x, w)
        return r, j.reshape(-1, 3, self.width)

    def navigation(self, x):
        """Unwhitened residuals (N, 3) in nT and d(model)/d(navigation pose) (N, 3, 6)."""
        r, j = self._run("navigation", x)
        return r, j.reshape(-1, 3, 6)

    def noise(self, x, v):
        """Per sample, with the variances ``v`` (B, 7) of its block's navigation (6) and sensor
        noise: the unwhitened residual (N, 3) nT, the traces (N, 2) of the navigation noise
        through the model (position part, attitude part), nT^2, the whitening matrices (N, 9)
        of the reading's noise (``weighting.reading_whitening``) and the whitened residual's
        norm (N,) (the ``noise`` kernel)."""
        r, traces, w, e = self._by_chunk("noise", x, (3, 2, 9, 1), lambda _, block: [v[block]])
        return r, traces, w, e[:, 0]

    def raw_residual(self, x):
        """Unwhitened residuals (N, 3) in nT."""
        eye = np.eye(3).ravel()
        return self._by_chunk(
            "residual", x, (3,), lambda _, block: [np.tile(eye, (block.size, 1))]
        )[0]

    def linearised_normals(self, x, w, each=None):
        """Per block: the Gauss-Newton normal matrix J^T J (B, width, width), gradient J^T r
        (B, width) and sum of squares (B,) of the whitened residuals at x (whitening matrices
        ``w`` (N, 9)), from ``each_linearised``: never the whole Jacobian (100 MB for 100
        sensors, faulted in afresh at each iteration). ``each(i, r, j)`` hears every block's
        residuals and Jacobians on the way too."""
        nb, nz = len(self.blocks), self.width
        h, g, sq = np.empty((nb, nz, nz)), np.empty((nb, nz)), np.empty(nb)

        def normals(i, r, j):
            jb, rb = j.reshape(-1, nz), r.ravel()
            h[i], g[i], sq[i] = jb.T @ jb, jb.T @ rb, rb @ rb
            if each is not None:
                each(i, r, j)

        self.each_linearised(x, w, normals)
        return h, g, sq

    def each_linearised(self, x, w, each):
        """``each(i, r, j)`` for every block i: its whitened residuals (n, 3) and their
        Jacobians (n, 3, width) at x (whitening matrices ``w`` (N, 9)), linearised a chunk of
        blocks at a time (``chunks``)."""
        z = np.asarray(x, float)[self.z_index]
        for kern, rows, part in self.chunks:
            data = (d[rows] for d in self.data)
            r, j = kern.run("linearised", z, self.block[rows], *data, w[rows])
            j = j.reshape(-1, 3, self.width)
            for i in part:
                mine = slice(int(self.start[i]) - rows.start, int(self.stop[i]) - rows.start)
                each(i, r[mine], j[mine])


def _joined(parts):
    """The rows of ``parts`` one after another: the array they are views of where they lie in it
    so already (``starts.window``'s samples), else a copy."""
    rows = consecutive(parts)
    return np.concatenate(parts) if rows is None else rows


def navigation_covariance(jn, nav_variance):
    """Covariance (n, 3, 3) nT^2 of the model reading from navigation noise of variances
    ``nav_variance`` ((6,) or per sample (n, 6)), propagated to first order by the Jacobians
    ``jn`` (n, 3, 6)."""
    # batched matmul: several times faster than the same product by einsum
    return (jn * np.asarray(nav_variance)[..., None, :]) @ np.swapaxes(jn, -1, -2)


def whitening(cov):
    """Whitening matrices (n, 9): W with W cov W^T = I, flattened row by row, for (n, 3, 3)
    symmetric positive definite: W = L^-1 of the Cholesky factor L, both lower triangular, in
    closed form (``inverse_cholesky``; numpy's batched cholesky and inv took 0.1 s a call on a
    million samples)."""
    a = np.asarray(cov, float)
    if a.ndim != 3 or a.shape[1:] != (3, 3):
        raise ValueError("whitening takes covariances (n, 3, 3)")

    def root(d):  # a pivot of the factorisation: NaN stays NaN, a non-positive one is refused
        if np.any(d <= 0):
            raise np.linalg.LinAlgError("whitening: a covariance is not positive definite")
        return np.sqrt(d)

    w = np.zeros((len(a), 9))
    for entry, (i, j) in zip(inverse_cholesky([a[:, i, j] for i, j in LOWER], root), LOWER):
        w[:, 3 * i + j] = entry
    return w


LOWER = ((0, 0), (1, 0), (2, 0), (1, 1), (2, 1), (2, 2))  # a 3 x 3's lower triangle


def inverse_cholesky(c, root):
    """The entries (``LOWER``'s order) of L^-1, L the Cholesky factor of the symmetric 3 x 3
    of lower-triangle entries ``c`` (``LOWER``'s order), its pivots' square roots by ``root``:
    of numpy arrays (``whitening``) or of casadi symbols (the ``noise`` kernel)."""
    c00, c10, c20, c11, c21, c22 = c
    l11 = root(c00)
    l21, l31 = c10 / l11, c20 / l11
    l22 = root(c11 - l21 * l21)
    l32 = (c21 - l31 * l21) / l22
    l33 = root(c22 - l31 * l31 - l32 * l32)
    w00, w11, w22 = 1 / l11, 1 / l22, 1 / l33
    return [
        w00,
        -l21 * w00 * w11,
        (l21 * l32 - l22 * l31) * w00 * w11 * w22,
        w11,
        -l32 * w11 * w22,
        w22,
    ]
