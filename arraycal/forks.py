"""Work shared among forked children: a map whose function only reads what the process holds
(each sensor's search over its prepared samples) run on every core, where Python's threads
would take turns holding the GIL for most of it.

``forked_map(func, items, workers)`` forks ``workers`` children, each of which maps ``func``
over every ``workers``-th item and sends its results back pickled; the parent puts them back
in order. A child's exception is raised in the parent, and its warnings are warned again
there (a child's own would go to its copy of the parent's record, and be lost); if the parent
is interrupted, the children are stopped. Where ``os.fork`` is missing (Windows) or unsafe
(macOS), with ``ARRAYCAL_FORK=0``, or with one worker, the map runs in place.
"""

import contextlib
import os
import pickle
import signal
import sys
import warnings


def fork_allowed():
    """Whether work may be forked here: not where ``os.fork`` is missing, not on macOS (a fork
    after its system libraries started threads is unsafe, as for multiprocessing), not with
    ``ARRAYCAL_FORK=0``."""
    unsafe = not hasattr(os, "fork") or sys.platform == "darwin"
    return not unsafe and os.environ.get("ARRAYCAL_FORK") != "0"


def fork():
    """``os.fork`` with the standard streams flushed first (a child's copy of a buffer would
    be written twice) and Python 3.12's warning on a fork beside threads silenced (a child runs
    only the function it is given, never the threads' work)."""
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return os.fork()


def send(fd, value):
    """Write ``value`` pickled, its length first, to the pipe ``fd``."""
    data = pickle.dumps(value)
    data = len(data).to_bytes(8, "little") + data
    while data:
        data = data[os.write(fd, data) :]


def receive(fd, nothing=None):
    """The value ``send`` wrote to the pipe ``fd`` (which is closed after), or ``nothing`` if
    the pipe was closed before one was sent."""
    with os.fdopen(fd, "rb") as pipe:
        size = pipe.read(8)
        if len(size) < 8:
            return nothing
        return pickle.loads(pipe.read(int.from_bytes(size, "little")))


def forked_map(func, items, workers, *, in_child=None):
    """``[func(x) for x in items]``, with the items shared among ``workers`` forked children
    (see the module docstring). ``in_child()`` runs first in each child (a library's threads
    that do not survive a fork, kept to the calling thread). The results must pickle."""
    items = list(items)
    workers = min(workers, len(items))
    if workers < 2 or not fork_allowed():
        return [func(x) for x in items]
    pending, shares = [], []  # children not yet collected: (pid, read end)
    try:
        for k in range(workers):
            read, write = os.pipe()
            pid = fork()
            if pid == 0:
                os.close(read)
                _child(func, items[k::workers], write, in_child)
            os.close(write)
            pending.append((pid, read))
        # a child blocked on a full pipe has finished its work: reading them in turn is enough
        while pending:
            pid, read = pending.pop(0)
            try:
                message = receive(read)  # (which closes it)
            except BaseException:
                pending.insert(0, (pid, None))
                raise
            shares.append(_result(message, os.waitpid(pid, 0)[1]))
    except BaseException:
        for pid, read in pending:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
            with contextlib.suppress(OSError):
                os.waitpid(pid, 0)
            if read is not None:
                with contextlib.suppress(OSError):
                    os.close(read)
        raise
    out = [None] * len(items)
    for k, share in enumerate(shares):
        out[k::workers] = share
    return out


def _child(func, share, write, in_child):
    """A child's side: map, send the results (or what it raised), and end without returning
    into the caller's code."""
    code = 0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            if in_child is not None:
                in_child()
            message = (True, [func(x) for x in share])
        except BaseException as err:  # noqa: BLE001  (sent to the parent, raised there)
            code, message = 1, (False, _picklable(err))
    message += ([(str(w.message), _category(w.category)) for w in caught],)
    try:
        send(write, message)
    except BaseException:  # noqa: BLE001  (results that do not pickle, a closed pipe)
        code = code or 2
    finally:
        for stream in (sys.stdout, sys.stderr):  # what the function wrote (os._exit drops it)
            with contextlib.suppress(Exception):
                stream.flush()
        os._exit(code)


def _category(category):
    """A warning's category as it can be sent: itself, or UserWarning where it does not pickle
    (a class made inside a function)."""
    try:
        pickle.dumps(category)
        return category
    except Exception:  # noqa: BLE001
        return UserWarning


def _picklable(err):
    try:
        pickle.dumps(err)
        return err
    except Exception:  # noqa: BLE001
        return RuntimeError(f"{type(err).__name__}: {err}")


def _result(message, status):
    """A child's results from its ``message``, or what it raised; ``status`` its exit status."""
    if message is None:
        raise RuntimeError(f"a forked worker ended without its results (status {status})")
    ok, value, caught = message
    for text, category in caught:
        warnings.warn(text, category, stacklevel=3)
    if not ok:
        raise value
    return value
