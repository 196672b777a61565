"""Atomic output: every file goes via a temporary file and a rename; inputs are never touched."""

import os
import tempfile
from pathlib import Path

from ..errors import InputError


def write_atomic(path, write):
    """Call ``write(tmp_path)`` for a temporary file beside ``path``, then rename it into place;
    on any failure the temporary is removed and ``path`` is left as it was."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # as an ordinary new file (mkstemp makes it 0600)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _umask():
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def write_text(path, text):
    """Write ``text`` to ``path`` atomically (UTF-8, newlines as given)."""
    write_atomic(path, lambda tmp: Path(tmp).write_text(text, encoding="utf-8", newline=""))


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
