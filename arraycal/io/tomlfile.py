"""TOML files (pass.toml, plan files, scenarios) read with one-line errors naming the file."""

import tomllib

from ..errors import InputError


def read_toml(path, missing="file not found"):
    """(text, data) of a TOML file; InputError with ``missing`` if it does not exist."""
    try:
        text = path.read_text(encoding="utf-8-sig")
        return text, tomllib.loads(text)
    except FileNotFoundError:
        raise InputError(missing, path) from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"not valid TOML: {err}", path) from None
    except OSError as err:  # a directory, no permission, a symlink loop
        raise InputError(f"cannot read: {err.strerror}", path) from None
