"""Work set aside: a function run in a forked child process while the caller goes on.

A solve's figure (matplotlib's import and the drawing, 1-2 s for 100 sensors) needs nothing
but the solution and the passes the process already holds, and writes only its own file, so
it can run on the second core while the process solves and writes its numbers.
``aside(func)`` forks, runs ``func()`` in the child and yields at once a ``Job``; calling it
waits for the child and raises what ``func`` raised; leaving the ``with`` block waits too.
With ``start``, the child runs ``start()`` at once (an import, the part of a figure that is
already known) and then waits for the value the caller gives ``Job.send``, and runs
``func(value)``: the figure's slow part overlaps the solve, not only the writing after it.
If the caller fails first, the child is stopped before the exception goes on, so a failed
command leaves no file behind it. Where ``os.fork`` is missing (Windows) or unsafe (macOS),
or with ``ARRAYCAL_FORK=0``, the work runs in place: ``func()`` first, or ``start`` and
``func`` when the value is sent. Warnings the child raises are its own (a figure's are
cosmetic).

The child must not start threads of the parent's libraries that do not survive a fork
(the compiled kernels' OpenMP): drawing and writing a file do not.
"""

import contextlib
import os
import pickle
import signal
import sys
import time

from ..forks import fork, fork_allowed, receive, send
from ..heap import give_back

_NOTHING = object()
STOP_S = 5.0  # a stopped child's time to end before it is killed


class Job:
    """The caller's side of the work set aside: ``send(value)`` (with ``start``), and a call
    that waits for it to finish and raises what it raised."""

    def __init__(self, pid=None, read=None, write=None, run=None):
        self.pid, self._read, self._write, self._run = pid, read, write, run
        self.done = False

    def send(self, value):
        if self.pid is None:  # in place (nothing to run: a job that was never set aside)
            if self._run is not None:
                self._run(value)
            return
        send(self._write, value)
        os.close(self._write)
        self._write = None

    def __call__(self):
        if self.done or self.pid is None:
            return
        self.done = True
        if self._write is not None:
            os.close(self._write)  # never sent: the child gets an empty message and stops
        message = receive(self._read)
        _, status = os.waitpid(self.pid, 0)
        _raise(message, status)

    def stop(self):
        if self.done or self.pid is None:
            return
        self.done = True
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signal.SIGTERM)
        # a child whose stop was swallowed (a library's bare ``except`` around its import)
        # reads an empty message and ends; one that still runs after STOP_S is killed
        for fd in (self._read, self._write):
            if fd is not None:
                os.close(fd)
        deadline = time.monotonic() + STOP_S
        while os.waitpid(self.pid, os.WNOHANG) == (0, 0):
            if time.monotonic() > deadline:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
                break
            time.sleep(0.01)


@contextlib.contextmanager
def aside(func, *, start=None):
    """Run ``func()`` (with ``start``: ``start()``, then ``func(value)`` once the caller
    sends it) beside the ``with`` block (see the module docstring)."""
    if not fork_allowed():
        if start is None:
            func()
            yield Job()
        else:
            yield Job(run=lambda value: (start(), func(value)))
        return
    # the child counts every page its parent has resident, freed or not (400 sensors: the
    # child that writes fits.csv.gz 1.59 GB at its peak, 0.95 GB with them given back first)
    give_back()
    read, write = os.pipe()  # child to parent: what it raised
    value_read, value_write = os.pipe() if start is not None else (None, None)
    pid = fork()
    if pid == 0:
        _child(func, start, pipes=(read, write, value_read, value_write))
    os.close(write)
    if value_read is not None:
        os.close(value_read)
    job = Job(pid, read, value_write)
    try:
        yield job
    except BaseException:
        job.stop()
        raise
    job()


def _child(func, start, *, pipes):
    """The child's side: run, send what it raised up ``write``, never return into the
    caller's code (``pipes``: ``aside``'s two pipes' ends, the value's None without start)."""
    read, write, value_read, value_write = pipes
    os.close(read)
    if value_write is not None:
        os.close(value_write)
    code = 0
    # stopped by the parent: as an exception, so that write_atomic removes its temporary
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
    try:
        if start is None:
            func()
        else:
            start()
            value = receive(value_read, _NOTHING)
            if value is not _NOTHING:
                func(value)
    except BaseException as err:  # noqa: BLE001  (sent to the parent, raised there)
        code = 1
        try:
            exc = pickle.dumps(err)
        except Exception:  # noqa: BLE001  (an exception that does not pickle)
            exc = b""
        with contextlib.suppress(OSError):
            send(write, (f"{type(err).__name__}: {err}", exc))
    finally:
        for stream in (sys.stdout, sys.stderr):
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)


def _raise(message, status):
    """Raise what the child sent (``message``), if it ended with a non-zero ``status``."""
    if status:
        text, exc = message or (f"status {status}", b"")
        try:
            err = pickle.loads(exc)
        except Exception:  # noqa: BLE001  (an exception that does not unpickle)
            err = None
        if isinstance(err, BaseException):
            raise err
        raise RuntimeError(f"the work set aside failed: {text}")
