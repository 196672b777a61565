"""What fresh memory costs on this machine: seconds to touch 0.5 GB (numpy's ones, huge pages
off as in the command) while 0 to 1.5 GB are already held, and again after freeing it and
waiting. Printed, not asserted.

On the 2-core machine these benchmarks run on (a virtual machine whose memory the host backs
only as the guest first touches it, and takes back as the guest frees it), a page the guest
has not touched lately costs the host's fault: up to 8 s a GB against 0.5 s a GB for memory
reused at once. A command's time there follows the fresh memory it touches, and so its peak;
this is much of the third by which the same command's time wanders from one run to the next.

Run: ``python benchmarks/touch.py`` (about half a minute).
"""

import resource
import time

import numpy as np

try:
    from numpy._core.multiarray import _set_madvise_hugepage
except ImportError:  # numpy 1
    from numpy.core.multiarray import _set_madvise_hugepage

GB = 1 << 30


def touch(gb):
    """(the array, wall s, system s) of 8-byte ones over ``gb`` GB."""
    r0, t = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    a = np.ones(int(gb * GB) // 8)
    dt, r = time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF)
    return a, dt, r.ru_stime - r0.ru_stime


if __name__ == "__main__":
    _set_madvise_hugepage(False)
    held = []
    for k in range(4):
        a, dt, sys_s = touch(0.5)
        print(f"holding {0.5 * k:.1f} GB: 0.5 GB touched in {dt:.2f} s ({sys_s:.2f} s system)")
        held.append(a)
    held.clear()
    for wait in (0, 1, 3, 6):
        a, _, _ = touch(0.5)
        del a
        time.sleep(wait)
        a, dt, sys_s = touch(0.5)
        del a
        print(f"freed, {wait} s later: 0.5 GB touched in {dt:.2f} s ({sys_s:.2f} s system)")
