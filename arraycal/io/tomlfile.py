"""TOML files (pass.toml, plan files, scenarios) read with one-line errors naming the file."""

import difflib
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


SITE_KEYS = ("lat_deg", "lon_deg", "height_m", "crs", "easting_m", "northing_m")


def unknown_keys(table, known, name):
    """What is wrong with the keys of ``table`` (the TOML table ``[name]``) that are not in
    ``known``, each with the known key it is likeliest a typo of; None if there are none."""
    unknown = [k for k in table if k not in known]
    if not unknown:
        return None

    def hint(key):
        near = difflib.get_close_matches(key, known, n=1, cutoff=0.6)
        return f"'{key}'" + (f" (did you mean '{near[0]}'?)" if near else "")

    return (
        f"[{name}] unknown key(s) {', '.join(map(hint, unknown))}; "
        f"the keys it takes: {', '.join(known)}"
    )
