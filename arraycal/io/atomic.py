"""Atomic output: every file goes via a temporary file and a rename; inputs are never touched."""

import functools
import inspect
import os
import shutil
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


def removed_on_failure(param="out"):
    """Decorate a function that writes into the directory named by its argument ``param``: if
    the call fails (any exception: bad input, a bug, an interrupt) and that directory did not
    exist before the call, it is removed again, with the parents the call created for it, so
    that a refused command leaves no empty or half-written --out behind. A directory that
    existed before is left alone (its files are replaced atomically; an output's last file,
    such as solution.json, says it finished)."""

    def decorate(func):
        signature = inspect.signature(func)

        @functools.wraps(func)
        def wrapper(*args, **kwargs):
            out = Path(signature.bind(*args, **kwargs).arguments[param]).absolute()
            new = None  # the outermost directory of ``out`` that does not exist yet
            while not (out.exists() or out.is_symlink()) and out != out.parent:
                new, out = out, out.parent
            try:
                return func(*args, **kwargs)
            except BaseException:
                if new is not None and new.is_dir() and not new.is_symlink():
                    shutil.rmtree(new, ignore_errors=True)
                raise

        return wrapper

    return decorate
