"""The joint NLP over every sensor, solved by IPOPT through casadi's ``nlpsol``.

The objective, over the unknowns x (``arraycal.nlp``; the NLP's variable is x / scale, of unit
order), is::

    f(x) = 1/2 sum_i |r_i(x)|^2 + 1/2 sum_j ((x_j - mu_j) / sigma_j)^2

(whitened residuals of every sample; priors where they are finite). IPOPT is given its value,
its gradient J^T r and the Gauss-Newton Hessian J^T J plus the priors' (positive semi-definite,
exact at zero residual) by casadi Callbacks over the compiled kernels (``arraycal.kernels``):
each IPOPT iteration costs one linearisation (residuals and Jacobians of all samples, for both
the gradient and the Hessian) and one residual evaluation per trial point. The Hessian is sparse:
each block's 20 unknowns (21 with own clocks' drift) together, and the diagonal.
"""

import contextlib
import signal
import threading

import casadi as ca
import numpy as np


class JointNLP:
    def __init__(self, samples, unknowns, mu, sig, *, opt):
        self.samples, self.scale = samples, unknowns.scale
        n = unknowns.n
        self.has_prior = np.flatnonzero(np.isfinite(sig) & (sig > 0))
        self.mu, self.sig = mu[self.has_prior], sig[self.has_prior]
        self.weights = None
        self.interrupted = []  # a SIGINT during the solve (see ``_interrupts``)
        self._cache = {}
        # sparsity of the upper triangle: z indices increase within a block, so a block's
        # (a <= c) entries are upper ones
        zi = samples.z_index
        self._upper = upper = np.triu_indices(zi.shape[1])
        rows = np.concatenate([zi[:, upper[0]].ravel(), np.arange(n)])
        cols = np.concatenate([zi[:, upper[1]].ravel(), np.arange(n)])
        keys = np.unique(cols * n + rows)  # column-major order
        colind = np.searchsorted(keys // n, np.arange(n + 1))
        self.sparsity = ca.Sparsity(n, n, colind.tolist(), (keys % n).tolist())
        self._block_pos = np.searchsorted(keys, zi[:, upper[1]] * n + zi[:, upper[0]])
        self._diag_pos = np.searchsorted(keys, np.arange(n) * (n + 1))
        self._callbacks = [_Callback(self, kind, n) for kind in ("f", "grad", "hess")]
        x, p = ca.MX.sym("x", n), ca.MX.sym("p", 0)
        opts = {
            "ipopt.print_level": 5 if opt.verbose else 0,
            "print_time": opt.verbose,
            "ipopt.sb": "yes",
            "ipopt.max_iter": opt.max_iter,
            "ipopt.tol": opt.tol,
            # near the solution the objective, a sum over 10^5 samples, stops changing before
            # its gradient reaches tol in floating point; stop there, not backtrack for ever
            "ipopt.acceptable_tol": 1e-3,
            "ipopt.acceptable_obj_change_tol": 1e-11,
            "ipopt.acceptable_iter": 1,
            "ipopt.mu_init": 1e-4,
            # the NaN the callbacks answer after a Ctrl-C (``_interrupts``) is not news for
            # stderr: the return status says when an evaluation failed
            "show_eval_warnings": False,
            "grad_f": self._callbacks[1],
            "hess_lag": self._callbacks[2],
        }
        f = self._callbacks[0](x, p)
        self.solver = ca.nlpsol("arraycal", "ipopt", {"x": x, "p": p, "f": f}, opts)

    def solve(self, x0, lbx, ubx, weights):
        """Minimise from x0 (physical units) with the whitening matrices ``weights`` (N, 9):
        (x, IPOPT's return_status, iterations)."""
        self.weights, self._cache = weights, {}
        with _interrupts() as self.interrupted:
            out = self.solver(x0=x0 / self.scale, lbx=lbx / self.scale, ubx=ubx / self.scale)
        if self.interrupted:
            raise KeyboardInterrupt
        stats = self.solver.stats()
        x = np.asarray(out["x"]).ravel() * self.scale
        return x, stats.get("return_status", "unknown"), int(stats.get("iter_count", 0))

    # evaluations at the NLP's variable xs = x / scale

    def value(self, xs):
        lin = self._cache.get("lin")
        if lin is not None and np.array_equal(lin[0], xs):
            return lin[1]
        x = xs * self.scale
        r = self.samples.residual(x, self.weights)
        return 0.5 * float(np.sum(r * r)) + self._prior(x)[0]

    def linearisation(self, xs):
        """(f, gradient, Hessian nonzeros) at xs, computed once per point."""
        lin = self._cache.get("lin")
        if lin is None or not np.array_equal(lin[0], xs):
            x = xs * self.scale
            h, g, sq = self.samples.linearised_normals(x, self.weights)
            pf, pg, ph = self._prior(x)
            n = x.size
            grad = np.bincount(self.samples.z_index.ravel(), g.ravel(), n) + pg
            d = self.scale[self.samples.z_index]  # (B, 20): d x_phys / d xs
            hs = (h * d[:, :, None] * d[:, None, :])[:, self._upper[0], self._upper[1]]
            vals = np.bincount(self._block_pos.ravel(), hs.ravel(), self.sparsity.nnz())
            vals[self._diag_pos] += ph * self.scale**2
            lin = (xs.copy(), 0.5 * float(sq.sum()) + pf, grad * self.scale, vals)
            self._cache["lin"] = lin
        return lin[1:]

    def _prior(self, x):
        """The priors' value, gradient (n,) and Hessian diagonal (n,), physical units."""
        e = (x[self.has_prior] - self.mu) / self.sig
        g, h = np.zeros(x.size), np.zeros(x.size)
        g[self.has_prior] = e / self.sig
        h[self.has_prior] = 1.0 / self.sig**2
        return 0.5 * float(e @ e), g, h


@contextlib.contextmanager
def _interrupts():
    """A list that records a SIGINT (Ctrl-C) received within the block, where Python's own
    handler is in place (the main thread), instead of a KeyboardInterrupt: raised inside a
    callback, casadi would take it for a failed evaluation (and say so on stderr) and go on.
    The callbacks answer NaN once it is set, which ends IPOPT at once, and the caller raises
    KeyboardInterrupt."""
    hit = []
    if (
        threading.current_thread() is not threading.main_thread()
        or signal.getsignal(signal.SIGINT) is not signal.default_int_handler
    ):
        yield hit
        return

    def handler(signum, frame):
        hit.append(signum)

    signal.signal(signal.SIGINT, handler)
    try:
        yield hit
    finally:
        signal.signal(signal.SIGINT, signal.default_int_handler)


class _Callback(ca.Callback):
    """One of the NLP's functions for casadi: ``f`` (x, p) -> f; ``grad`` (x, p) -> (f,
    grad_f_x); ``hess`` (x, p, lam_f, lam_g) -> the upper triangle of lam_f times the Hessian;
    ``reverse`` (x, p, f, adj_f) -> (adj_x, adj_p), the objective's reverse derivative (which
    casadi asks for when it builds the NLP)."""

    _NAMES = {
        "f": (["x", "p"], ["f"]),
        "grad": (["x", "p"], ["f", "grad_f_x"]),
        "hess": (["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        "reverse": (["x", "p", "out_f", "adj_f"], ["adj_x", "adj_p"]),
    }

    def __init__(self, nlp, kind, n, name=None, *, opts=None):
        ca.Callback.__init__(self)
        self.nlp, self.kind, self.nx = nlp, kind, n
        self.names_in, self.names_out = self._NAMES[kind]
        self.construct(name or f"arraycal_{kind}", opts or {})

    def get_n_in(self):
        return len(self.names_in)

    def get_n_out(self):
        return len(self.names_out)

    def get_name_in(self, i):
        return self.names_in[i]

    def get_name_out(self, i):
        return self.names_out[i]

    def get_sparsity_in(self, i):
        name = self.names_in[i]
        if name == "x":
            return ca.Sparsity.dense(self.nx, 1)
        return ca.Sparsity.dense(0, 1) if name in ("p", "lam_g") else ca.Sparsity.dense(1, 1)

    def get_sparsity_out(self, i):
        name = self.names_out[i]
        if name in ("grad_f_x", "adj_x"):
            return ca.Sparsity.dense(self.nx, 1)
        if name == "triu_hess_gamma_x_x":
            return self.nlp.sparsity
        return ca.Sparsity.dense(0, 1) if name == "adj_p" else ca.Sparsity.dense(1, 1)

    def has_reverse(self, nadj):
        return self.kind == "f" and nadj == 1

    def get_reverse(self, nadj, name, inames, onames, opts):
        self._reverse = _Callback(self.nlp, "reverse", self.nx, name, opts=opts)
        return self._reverse

    def eval(self, arg):
        if self.nlp.interrupted:
            return self._nan()
        xs = np.asarray(arg[0], float).ravel()
        if self.kind == "f":
            return [self.nlp.value(xs)]
        f, grad, vals = self.nlp.linearisation(xs)
        if self.kind == "grad":
            return [f, grad]
        if self.kind == "hess":
            return [ca.DM(self.nlp.sparsity, vals * float(arg[2]))]
        return [grad * float(arg[3]), ca.DM(0, 1)]

    def _nan(self):
        nan = np.full(self.nx, np.nan)
        if self.kind == "f":
            return [np.nan]
        if self.kind == "grad":
            return [np.nan, nan]
        if self.kind == "hess":
            return [ca.DM(self.nlp.sparsity, np.full(self.nlp.sparsity.nnz(), np.nan))]
        return [nan, ca.DM(0, 1)]
