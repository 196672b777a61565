"""The one check of a number read from a TOML file (pass.toml, plan.toml, a scenario) or the
command line: a finite int or float (never a bool: TOML's ``true`` is not 1 s), within what the
caller allows. Errors name the key and the file, and say what was expected."""

import math

from .errors import InputError


def number(value, what, path=None, *, expect="a number", allowed=None, integer=False):
    """``value`` as a float (an int where ``integer``), or InputError ``"{what} must be
    {expect}, got {value!r}"``: when it is not a finite number, not whole where ``integer``, or
    ``allowed(value)`` is false."""
    ok = (
        not isinstance(value, bool)
        and isinstance(value, int | float)
        and math.isfinite(value)
        and (not integer or float(value).is_integer())
        and (allowed is None or bool(allowed(value)))
    )
    if not ok:
        raise InputError(f"{what} must be {expect}, got {value!r}", path)
    return int(value) if integer else float(value)


def positive(value, what, path=None, *, at_most=None, unit=""):
    """A number > 0 (and <= ``at_most``, where given): ``number`` for sizes, rates and sigmas."""
    expect = "a positive number" + (f" of {unit}" if unit else "")
    if at_most is not None:
        expect += f" (at most {at_most:g})"
    return number(
        value,
        what,
        path,
        expect=expect,
        allowed=lambda v: v > 0 and (at_most is None or v <= at_most),
    )
