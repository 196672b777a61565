"""Atomic output: every file goes via a temporary file and a rename; inputs are never touched."""

import os
import tempfile
from pathlib import Path

from ..errors import InputError


def write_text(path, text):
    """Write ``text`` to ``path`` via a temporary file in the same directory and ``os.replace``."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def prepare_output_dir(out, inputs=()):
    """Create the output directory ``out``; refuse it if it is, or lies inside, an input directory
    (a pass directory), or is an input file. Returns the resolved output path.
    """
    out = Path(out).resolve()
    for item in inputs:
        item = Path(item).resolve()
        if out == item or (item.is_dir() and item in out.parents):
            raise InputError(
                f"output directory would be inside input {item}; choose another --out", out
            )
    if out.exists() and not out.is_dir():
        raise InputError("--out exists and is not a directory", out)
    out.mkdir(parents=True, exist_ok=True)
    return out
