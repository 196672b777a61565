"""The ``arraycal`` command line: parses options, calls one library function, writes or prints."""

from .main import main

__all__ = ["main"]
