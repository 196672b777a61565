"""The C library's heap: its free pages given back to the system (glibc's ``malloc_trim``).

glibc keeps freed blocks for reuse, in the middle of its heaps as well as at their top. Where
much of a process's memory has just been freed and is not wanted again soon (a parsed file's
columns, a solve's prepared readings once windowed), giving it back keeps the peak down: the
next arrays are made of fresh pages instead of sitting beside the freed ones. Nothing where the
C library is not glibc.
"""

import contextlib
import ctypes
import sys

TRIM_EVERY_BYTES = 32 << 20  # ``Giver``: freed this much, give it back (a trim: about 3 ms)


def give_back():
    """Give the heaps' free pages back to the system (about 3-40 ms, with the heap's size)."""
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None).malloc_trim(0)


class Giver:
    """Counts the bytes let go (``freed(n)``) and gives the heap's free pages back (``give``,
    by default ``give_back``) every TRIM_EVERY_BYTES of them."""

    def __init__(self, give=None):
        self.pending, self.give = 0, give

    def freed(self, nbytes):
        self.pending += nbytes
        if self.pending >= TRIM_EVERY_BYTES:
            (self.give or give_back)()
            self.pending = 0
