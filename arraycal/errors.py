"""Exceptions that carry a user-facing one-line message and the CLI exit code.

Exit codes (documented in the README and ``arraycal --help``):

====  ============================================================
0     success
1     internal error (a bug: please report it)
2     usage error (bad command-line options)
3     bad input (a file is missing, malformed or implausible)
4     at least one sensor failed: the solver did not converge, or its channel is dead
5     at least one sensor is unobservable from the data given
6     at least one sensor's fit fails the goodness-of-fit gates (``misfit``): its data or the
      metadata (coil, navigation, monitor) are wrong, and more lines will not help
7     at least one sensor moved between passes (``moved``): its pose is reported per pass
====  ============================================================
"""

EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_BAD_INPUT = 3
EXIT_NOT_CONVERGED = 4
EXIT_UNOBSERVABLE = 5
EXIT_MISFIT = 6
EXIT_MOVED = 7


class ArraycalError(Exception):
    """Base class: ``str(err)`` is the one-line message shown to the user."""

    exit_code = EXIT_INTERNAL


class InputError(ArraycalError, ValueError):
    """A file or setting is missing, malformed or implausible.

    The message names the file, the line or column where known, and what is wrong.
    """

    exit_code = EXIT_BAD_INPUT

    def __init__(self, what, path=None, line=None, column=None):
        where = str(path) if path is not None else ""
        if line is not None:
            where += f", line {line}"
        if column is not None:
            where += f", column '{column}'"
        super().__init__(f"{where}: {what}" if where else what)
        self.what, self.path, self.line, self.column = what, path, line, column
