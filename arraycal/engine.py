"""Running many pure tasks on Dask distributed: a study's Monte Carlo runs, Table 4's runs.

An ``Engine`` maps a function over items and returns the results in the items' order, so that
they never depend on how many workers ran them or in what order they finished. It runs on

- an embedded ``LocalCluster`` (the default): ``workers`` processes on this machine, each
  running one task at a time; the compiled kernels' OpenMP loop in each gets the cores left to
  it (``cores // workers``, at least one), so the workers never oversubscribe the machine;
- a running Dask cluster (``scheduler="tcp://HOST:8786"``, started with ``dask scheduler`` and
  ``dask worker tcp://HOST:8786``; every worker needs arraycal importable);
- this process, one task after another (``scheduler="sync"``): no Dask at all, for tests and
  debugging.

Faults: a task whose worker dies is run again on another worker (Dask's scheduler does this,
up to ``distributed.scheduler.allowed-failures`` times, 3 unless configured); a task that raises
is tried again ``retries`` times. A task whose workers keep dying is handed to ``lost(item,
reason)`` where one is given (the study counts it as a miss), else its error is raised.
"""

import logging
import os
import uuid

from .errors import InputError
from .kernels import available_cores

SYNC = "sync"


class Engine:
    """A context manager that runs tasks (see the module docstring)."""

    def __init__(self, *, workers=None, scheduler=None, threads_per_worker=None, retries=2):
        if workers is not None and workers < 1:
            raise ValueError("workers must be at least 1")
        self.workers = workers or available_cores()
        self.scheduler = scheduler
        self.threads_per_worker = threads_per_worker or max(1, available_cores() // self.workers)
        self.retries = retries
        self._client = None
        self._cluster = None
        self._environ = None

    @property
    def synchronous(self):
        return self.scheduler == SYNC

    def __enter__(self):
        if self.synchronous:
            return self
        import dask
        from distributed import Client, LocalCluster

        if self.scheduler is None:
            self._environ = dict(os.environ)
            with dask.config.set(_WORKER_CONFIG):
                self._cluster = LocalCluster(
                    n_workers=self.workers,
                    threads_per_worker=1,
                    processes=True,
                    dashboard_address=":0",  # any free port: 8787 may be taken
                    silence_logs=logging.ERROR,
                    # the nannies' env wins over the variables of this process
                    env={"OMP_NUM_THREADS": str(self.threads_per_worker)},
                )
            _restore(self._environ)
            self._client = Client(self._cluster)
        else:
            try:
                self._client = Client(self.scheduler, timeout="10s")
            except OSError as err:
                raise InputError(f"no Dask scheduler at {self.scheduler} ({err})") from None
        return self

    def __exit__(self, *exc):
        if self._client is not None:
            self._client.close()
        if self._cluster is not None:
            self._cluster.close()
            _restore(self._environ)
        self._client = self._cluster = None

    @property
    def client(self):
        """The ``distributed.Client`` (None when synchronous or outside the ``with`` block)."""
        return self._client

    @property
    def scheduler_address(self):
        """The scheduler's address (the embedded cluster's too), for other clients."""
        return None if self._client is None else self._client.scheduler.address

    def worker_pids(self):
        """The process ids of the workers (empty when synchronous)."""
        if self._client is None:
            return []
        return sorted(self._client.run(os.getpid).values())

    def map(self, fn, items, *, shared=None, progress=None, lost=None):
        """``[fn(shared, item) for item in items]`` (``fn(item)`` when ``shared`` is None), in
        the items' order. ``shared`` goes to the workers once; ``progress(done, total)`` hears
        of each result; ``lost(item, reason)`` stands in for a task whose workers kept dying."""
        items = list(items)
        args = (lambda item: (item,)) if shared is None else (lambda item: (shared, item))
        if self.synchronous:
            out = []
            for k, item in enumerate(items):
                out.append(fn(*args(item)))
                if progress:
                    progress(k + 1, len(items))
            return out
        if self._client is None:
            raise RuntimeError("an Engine runs tasks inside its 'with' block")
        from distributed import as_completed

        client, tag = self._client, uuid.uuid4().hex[:12]
        if shared is not None:
            # a task holding the value, not scattered data: if its worker dies it is made again
            shared = client.submit(_value, shared, key=f"shared-{tag}", pure=False)
        futures = {
            client.submit(
                fn, *args(item), key=f"{_name(fn)}-{tag}-{k}", retries=self.retries, pure=False
            ): k
            for k, item in enumerate(items)
        }
        out = [None] * len(items)
        for done, future in enumerate(as_completed(futures), 1):
            k = futures[future]
            if future.status == "error" and lost is not None and _killed(future):
                out[k] = lost(items[k], f"its worker died repeatedly ({future.exception()})")
            else:
                out[k] = future.result()
            future.release()
            if progress:
                progress(done, len(items))
        return out


# Dask settings for the embedded cluster's workers (the nannies keep them for the workers they
# restart): one BLAS thread; no MALLOC_TRIM_THRESHOLD_ (Dask's default sets it, which switches off
# glibc's adaptive mmap threshold: every large numpy array is then mapped and unmapped anew, and
# a study's run took 15-30 % more CPU); no statistical profiler sampling every thread's stack
# every 10 ms. The kernels' OpenMP threads go in the nannies' env.
_WORKER_CONFIG = {
    "distributed.nanny.pre-spawn-environ": {"MKL_NUM_THREADS": 1, "OPENBLAS_NUM_THREADS": 1},
    "distributed.worker.profile.enabled": False,
}


def _restore(environ):
    """Put this process's environment back as ``environ``: a nanny writes its workers' settings
    (OMP_NUM_THREADS, ...) into it before it starts each worker, and they would otherwise reach
    every later child process and override the next cluster's settings."""
    for key in set(os.environ) | set(environ):
        if key not in environ:
            del os.environ[key]
        elif os.environ.get(key) != environ[key]:
            os.environ[key] = environ[key]


def _value(x):
    return x


def _name(fn):
    return getattr(fn, "__name__", "task").strip("_") or "task"


def _killed(future):
    from distributed import KilledWorker

    return isinstance(future.exception(), KilledWorker)
