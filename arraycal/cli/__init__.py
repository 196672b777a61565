"""The ``arraycal`` command line: parses options, calls one library function, writes or prints."""

from . import study as _study  # noqa: F401  (registers `arraycal study` on the group)
from .main import main

__all__ = ["main"]
