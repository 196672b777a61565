"""The ``arraycal`` command line: parses options, calls one library function, writes or prints."""

import ctypes
import os
import sys


def _tune_large_frees():
    """glibc's handling of a solve's large arrays, fixed where its defaults are dynamic: blocks
    of 64 MB or more are mapped and given back to the system when freed;
    smaller ones (a pass's arrays, tens of MB) come from the heap and are reused there, its top
    given back beyond 16 MB free. Given back at every free (the earlier setting, 256 kB), each
    new array was fresh pages to fault in: the 100-sensor command (``benchmarks/
    bench_command.py``'s files) faulted 1.2 million times (4.7 GB, 2.5-3.3 s of system time),
    now 250 thousand (0.9 s), and finished 3 s sooner for 35 MB more peak memory (531 MB
    against 496 MB). glibc's defaults raise the threshold to 32 MB after the first large free
    and keep the heap: the peak was 15 % higher. A process-wide setting, so here and not in
    the library."""
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL("libc.so.6")
            libc.mallopt(-3, 64 << 20)  # M_MMAP_THRESHOLD
            libc.mallopt(-1, 16 << 20)  # M_TRIM_THRESHOLD
        except (OSError, AttributeError):
            pass


def _no_huge_page_stalls():
    """Stop numpy asking the kernel for transparent huge pages on its large arrays (unless the
    user set NUMPY_MADVISE_HUGEPAGE). Where the kernel compacts memory to find one (its THP
    defrag at 'madvise', a common default), a fresh array can stall for a second: the
    100-sensor command (``benchmarks/bench_command.py``'s files) took 15.3 s with them and
    11.9 s without on the 2-core machine (7.9 s and 4.3 s of system time)."""
    if "NUMPY_MADVISE_HUGEPAGE" not in os.environ:
        try:
            from numpy._core.multiarray import _set_madvise_hugepage
        except ImportError:  # numpy 1
            from numpy.core.multiarray import _set_madvise_hugepage
        _set_madvise_hugepage(False)


_tune_large_frees()
_no_huge_page_stalls()
# pyarrow's default pool (mimalloc) kept the CSV reader's freed buffers resident (34 MB of the
# 100-sensor command's peak): the C library's allocator gives them back; a user's setting wins
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")

from . import jobs, study, watch  # noqa: E402, F401  (register their commands on main)
from .main import main  # noqa: E402

__all__ = ["main"]
