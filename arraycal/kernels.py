"""Per-sample casadi Functions evaluated over many samples at once, compiled to C where possible.

A kernel is a casadi Function of one sample whose first input is the unknowns ``z`` of the
sample's block (``arraycal.nlp``) and whose other inputs are the sample's data. ``Kernels.run``
evaluates it over N samples, each taking its block's z, and returns one (N, width) array per
output, each row the output's column-major entries.

Where a C compiler is found, the kernels are written out by casadi's code generator with a loop
over the samples on every core (OpenMP), compiled once, and kept in a cache directory under a
name from the hash of their source (``ARRAYCAL_CACHE``, else ``$XDG_CACHE_HOME/arraycal`` or
``~/.cache/arraycal``). Without one (or with ``ARRAYCAL_COMPILE=0``), casadi's virtual machine
evaluates the same Functions mapped over chunks of samples: the same numbers to rounding
(``tests/test_kernels.py``), several times slower.
"""

import ctypes
import hashlib
import os
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import casadi as ca
import numpy as np
from threadpoolctl import threadpool_limits

CHUNK = 4096  # samples per mapped call of the virtual machine


def available_cores():
    """The cores this process may run on (its CPU affinity; all of them where unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def cores_to_use():
    """The cores this process's work may take: ``available_cores``, at most OMP_NUM_THREADS
    where that is set to a number (a study's worker gets its share, ``arraycal.engine``)."""
    try:
        share = int(os.environ.get("OMP_NUM_THREADS", ""))
    except ValueError:
        share = 0
    return max(1, min(available_cores(), share)) if share > 0 else available_cores()


_LOOP = r"""
#include <stdlib.h>
/* Evaluate kernel NAME on n samples: sample i reads z + z_width * block[i] and, for input k,
   data[k] + width[k] * row[i] (row NULL: i); it writes output k at out[k] + out_width[k] * i. */
#define ARRAYCAL_LOOP(NAME)                                                                    \
  int arraycal_##NAME(long long n, const double *z, long long z_width, const long long *block, \
                      const long long *row, const double **data, const long long *width,       \
                      double **out, const long long *out_width) {                              \
    casadi_int sz_arg, sz_res, sz_iw, sz_w;                                                    \
    NAME##_work(&sz_arg, &sz_res, &sz_iw, &sz_w);                                              \
    int n_in = NAME##_n_in(), n_out = NAME##_n_out(), err = 0;                                 \
    _Pragma("omp parallel reduction(|:err)") {                                                 \
      const casadi_real **arg = malloc(sizeof(casadi_real *) * (sz_arg + n_in));               \
      casadi_real **res = malloc(sizeof(casadi_real *) * (sz_res + n_out));                    \
      casadi_int *iw = malloc(sizeof(casadi_int) * (sz_iw + 1));                               \
      casadi_real *w = malloc(sizeof(casadi_real) * (sz_w + 1));                               \
      _Pragma("omp for schedule(static)") for (long long i = 0; i < n; ++i) {                  \
        arg[0] = z + z_width * block[i];                                                       \
        long long j = row ? row[i] : i;                                                        \
        for (int k = 1; k < n_in; ++k) arg[k] = data[k - 1] + width[k - 1] * j;                \
        for (int k = 0; k < n_out; ++k) res[k] = out[k] + out_width[k] * i;                    \
        err |= NAME(arg, res, iw, w, 0);                                                       \
      }                                                                                        \
      free(arg);                                                                               \
      free(res);                                                                               \
      free(iw);                                                                                \
      free(w);                                                                                 \
    }                                                                                          \
    return err;                                                                                \
  }
"""


class Kernels:
    """Named per-sample Functions (see the module docstring), compiled together."""

    def __init__(self, functions):
        self.functions = {f.name(): f for f in functions}
        self._lib = _compile(functions) if _compile_wanted() else None
        self._maps = {}

    @property
    def compiled(self):
        return self._lib is not None

    def run(self, name, z, block, *data, row=None):
        """Outputs of kernel ``name``, each (N, width): ``z`` (B, nz) block unknowns, ``block``
        (N,) each sample's row of z, ``data`` one (N, width) array per further input, or, with
        ``row`` (N,), one (M, width) array whose row ``row[i]`` is sample i's."""
        f = self.functions[name]
        z = np.ascontiguousarray(z, float)
        block = np.ascontiguousarray(block, np.int64)
        n = block.size
        m = n if row is None else len(data[0])
        data = [np.ascontiguousarray(np.asarray(d, float).reshape(m, -1)) for d in data]
        if row is not None:
            row = np.ascontiguousarray(row, np.int64)
        # the C loop trusts these: a wrong width or index would read out of bounds
        sizes = [f.numel_in(i) for i in range(f.n_in())]
        if [z.shape[1]] + [d.shape[1] for d in data] != sizes:
            raise ValueError(f"kernel {name} takes widths {sizes}")
        if n and (block.min() < 0 or block.max() >= len(z)):
            raise IndexError(f"kernel {name}: block index outside z")
        if row is not None and n and (row.min() < 0 or row.max() >= m or row.size != n):
            raise IndexError(f"kernel {name}: row index outside the data")
        out = [np.empty((n, f.numel_out(i))) for i in range(f.n_out())]
        if n == 0:
            return out
        if self._lib is not None:
            self._run_c(name, z, block, row, data=data, out=out)
        else:
            self._run_vm(f, z, block, row, data=data, out=out)
        return out

    def _run_c(self, name, z, block, row, *, data, out):
        ptr = ctypes.POINTER(ctypes.c_double)

        def ptrs(arrays):
            return (ptr * max(len(arrays), 1))(*[a.ctypes.data_as(ptr) for a in arrays])

        def ints(values):
            return (ctypes.c_longlong * max(len(values), 1))(*values)

        err = getattr(self._lib, f"arraycal_{name}")(
            ctypes.c_longlong(block.size),
            z.ctypes.data_as(ptr),
            ctypes.c_longlong(z.shape[1]),
            block.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
            None if row is None else row.ctypes.data_as(ctypes.POINTER(ctypes.c_longlong)),
            ptrs(data),
            ints([d.shape[1] for d in data]),
            ptrs(out),
            ints([o.shape[1] for o in out]),
        )
        if err:
            raise FloatingPointError(f"kernel {name} failed to evaluate")

    def _run_vm(self, f, z, block, row, *, data, out):
        if f.name() not in self._maps:
            self._maps[f.name()] = f.map(CHUNK, "thread", available_cores())
        mapped, n = self._maps[f.name()], block.size
        for start in range(0, n, CHUNK):
            rows = np.arange(start, start + CHUNK).clip(max=n - 1)  # the last chunk repeats
            at = rows if row is None else row[rows]
            args = [z[block[rows]].T] + [d[at].T for d in data]
            res = mapped(*args)
            res = res if isinstance(res, (list, tuple)) else [res]
            m = min(CHUNK, n - start)
            for i, (o, r) in enumerate(zip(out, res)):
                # sample j occupies columns j c .. (j + 1) c of the mapped (r, CHUNK c) output
                r = np.asarray(r).reshape(f.size1_out(i), CHUNK, f.size2_out(i))
                o[start : start + m] = r.transpose(1, 2, 0).reshape(CHUNK, -1)[:m]


def one_thread():
    """Keep the compiled kernels' loop (OpenMP) to the calling thread, for a forked child: GNU
    OpenMP has no fork handler, and a child's parallel region would wait forever for the
    parent's threads, which it does not have."""
    if _LIBRARIES:
        _LIBRARIES[0].omp_set_num_threads(1)


def blas_single_threaded():
    """A context in which numpy's BLAS keeps to one thread. The kernels' loop uses every core;
    BLAS threads left spinning after the small products between kernel calls take the cores
    from it (the 100-sensor solve of ``benchmarks/bench_solve.py`` ran 1.4 times slower)."""
    return threadpool_limits(1, user_api="blas")


def _compile_wanted():
    return os.environ.get("ARRAYCAL_COMPILE", "1") != "0" and shutil.which("gcc") is not None


def cache_dir():
    if os.environ.get("ARRAYCAL_CACHE"):
        return Path(os.environ["ARRAYCAL_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "arraycal"


def _compile(functions):
    """The shared library of ``functions`` (from the cache, else compiled into it, or into a
    temporary folder where the cache cannot be written); None, with a warning, if it cannot be
    built."""
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("arraycal_kernels.c", {"with_header": False})
        for f in functions:
            gen.add(f)
        source = Path(gen.generate(str(Path(tmp)) + os.sep)).read_text()
    source += _LOOP + "".join(f"ARRAYCAL_LOOP({f.name()})\n" for f in functions)
    key = hashlib.sha256(source.encode()).hexdigest()[:20]
    error = None
    for folder in (cache_dir(), Path(tempfile.gettempdir()) / f"arraycal-{os.getuid()}"):
        try:
            folder.mkdir(parents=True, exist_ok=True)
            lib = folder / f"kernels-{key}.so"
            if not lib.exists():
                _build(source, lib)
            return _load(lib)
        except (OSError, subprocess.SubprocessError) as exc:
            error = exc
    warnings.warn(
        f"could not compile the model kernels ({error}); using casadi's virtual machine "
        "(several times slower)",
        stacklevel=3,
    )
    return None


_LIBRARIES = []  # the kernels' libraries loaded (they share one OpenMP runtime)


def _load(lib):
    """Load the kernels' library with idle OpenMP threads sleeping instead of spinning on the
    cores numpy works on next: OpenMP reads OMP_WAIT_POLICY once, as it loads, so it is set
    for the load alone (unless the user set it) and the environment is left as it was."""
    before = os.environ.get("OMP_WAIT_POLICY")
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    try:
        _LIBRARIES.append(ctypes.CDLL(str(lib)))
        return _LIBRARIES[-1]
    finally:
        if before is None:
            os.environ.pop("OMP_WAIT_POLICY", None)


def _build(source, lib):
    fd, tmp_lib = tempfile.mkstemp(suffix=".so", dir=lib.parent)
    os.close(fd)
    src = Path(tmp_lib).with_suffix(".c")
    try:
        src.write_text(source)
        cmd = ["gcc", "-O2", "-fPIC", "-shared", "-fopenmp", str(src), "-o", tmp_lib, "-lm"]
        subprocess.run(cmd, check=True, capture_output=True, timeout=300)
        os.replace(tmp_lib, lib)  # atomic: another process never sees half a library
    finally:
        src.unlink(missing_ok=True)
        Path(tmp_lib).unlink(missing_ok=True)
