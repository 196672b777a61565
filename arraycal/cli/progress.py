"""Progress on stderr: a self-updating line on a terminal, nothing when stderr is not a terminal."""

import sys
import time


class Progress:
    def __init__(self, label, enabled=None):
        self.label = label
        self.enabled = sys.stderr.isatty() if enabled is None else enabled
        self.t0 = time.monotonic()

    def __call__(self, done, total):
        """Report ``done`` of ``total`` steps (``total`` None: open-ended)."""
        if not self.enabled:
            return
        elapsed = time.monotonic() - self.t0
        if total is None:  # open-ended work: a count
            sys.stderr.write(f"\r{self.label}: {done} {elapsed:5.0f} s")
            sys.stderr.flush()
            return
        eta = elapsed / done * (total - done) if done else 0.0
        width = 30
        bar = "#" * int(width * done / total)
        sys.stderr.write(
            f"\r{self.label} [{bar:<{width}}] {done}/{total} {elapsed:5.0f} s, {eta:4.0f} s left"
        )
        if done == total:
            sys.stderr.write("\n")
        sys.stderr.flush()

    def close(self):
        """End an open-ended progress line."""
        if self.enabled:
            sys.stderr.write("\n")
            sys.stderr.flush()
