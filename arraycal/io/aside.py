"""Work set aside: a function run in a forked child process while the caller goes on.

A solve's figure (matplotlib's import and the drawing, 1-2 s for 100 sensors) needs nothing
but the solution and the passes the process already holds, and writes only its own file, so
it can run on the second core while the process writes its numbers. ``aside(func)`` forks,
runs ``func()`` in the child and yields at once a ``wait()``, which waits for the child and
raises what ``func`` raised; leaving the ``with`` block waits too. If the caller fails first,
the child is stopped before the exception goes on, so a failed command leaves no file behind
it. Where ``os.fork`` is missing (Windows) or unsafe (macOS), or with ``ARRAYCAL_FORK=0``,
``func`` runs in place, first. Warnings the child raises are its own (a figure's are cosmetic).

The child must not start threads of the parent's libraries that do not survive a fork
(the compiled kernels' OpenMP): drawing and writing a file do not.
"""

import contextlib
import os
import pickle
import signal
import sys
import warnings


@contextlib.contextmanager
def aside(func):
    """Run ``func()`` beside the ``with`` block (see the module docstring)."""
    # macOS: a fork after its system libraries started threads is unsafe (as multiprocessing)
    in_place = not hasattr(os, "fork") or sys.platform == "darwin"
    if in_place or os.environ.get("ARRAYCAL_FORK") == "0":
        func()
        yield lambda: None
        return
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    read, write = os.pipe()
    with warnings.catch_warnings():  # Python 3.12 on a fork with threads: the child does not
        warnings.simplefilter("ignore", DeprecationWarning)  # use them (module docstring)
        pid = os.fork()
    if pid == 0:  # the child: run, send what it raised, never return into the caller's code
        os.close(read)
        code = 0
        # stopped by the parent: as an exception, so that write_atomic removes its temporary
        signal.signal(signal.SIGTERM, lambda *_: sys.exit(1))
        try:
            func()
        except BaseException as err:  # noqa: BLE001  (sent to the parent, raised there)
            code = 1
            try:
                exc = pickle.dumps(err)
            except Exception:  # noqa: BLE001  (an exception that does not pickle)
                exc = b""
            with contextlib.suppress(OSError):
                _send(write, pickle.dumps((f"{type(err).__name__}: {err}", exc)))
        finally:
            for stream in (sys.stdout, sys.stderr):
                with contextlib.suppress(Exception):
                    stream.flush()
            os._exit(code)
    os.close(write)
    done = []

    def wait():
        if done:
            return
        done.append(True)
        with os.fdopen(read, "rb") as pipe:
            message = pipe.read()
        _, status = os.waitpid(pid, 0)
        _raise(message, status)

    try:
        yield wait
    except BaseException:
        if not done:
            done.append(True)
            with contextlib.suppress(ProcessLookupError):
                os.kill(pid, signal.SIGTERM)
            os.waitpid(pid, 0)
            os.close(read)
        raise
    wait()


def _raise(message, status):
    """Raise what the child sent (``message``), if it ended with a non-zero ``status``."""
    if status:
        text, exc = pickle.loads(message) if message else (f"status {status}", b"")
        try:
            err = pickle.loads(exc)
        except Exception:  # noqa: BLE001  (an exception that does not unpickle)
            err = None
        if isinstance(err, BaseException):
            raise err
        raise RuntimeError(f"the work set aside failed: {text}")


def _send(fd, data):
    while data:
        data = data[os.write(fd, data) :]
