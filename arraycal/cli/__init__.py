"""The ``arraycal`` command line: parses options, calls one library function, writes or prints."""

import ctypes
import os
import sys


def _return_large_frees():
    """Have glibc give every block of 256 kB or more back to the system when it is freed. By
    default it raises that threshold after the first large free (up to 32 MB) and keeps later
    blocks in its heap, where a solve's passing arrays (tens of MB each) pile up: 15 % of the
    peak memory of a 100-sensor solve. A process-wide setting, so here and not in the library."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6").mallopt(-3, 1 << 18)  # M_MMAP_THRESHOLD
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


_return_large_frees()
_no_huge_page_stalls()
# pyarrow's default pool (mimalloc) kept the CSV reader's freed buffers resident (34 MB of the
# 100-sensor command's peak): the C library's allocator gives them back; a user's setting wins
os.environ.setdefault("ARROW_DEFAULT_MEMORY_POOL", "system")

from . import jobs, study, watch  # noqa: E402, F401  (register their commands on main)
from .main import main  # noqa: E402

__all__ = ["main"]
