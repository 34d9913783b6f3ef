"""The one TOML reader and writer: errors name the file (and the line of a syntax error)."""

from __future__ import annotations

import tomllib
from pathlib import Path

from mechhw.errors import InputError

__all__ = ["dumps_toml", "read_toml"]


def read_toml(path) -> dict:
    """A TOML file's tables as a dict; InputError naming the file on any failure."""
    path = Path(path)
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except FileNotFoundError:
        raise InputError(path, "", "no such file") from None
    except IsADirectoryError:
        raise InputError(path, "", "is a directory, not a file") from None
    except PermissionError:
        raise InputError(path, "", "permission denied") from None
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, "", f"TOML syntax error: {e}") from None
    except UnicodeDecodeError:
        raise InputError(path, "", "not a UTF-8 text file") from None


def dumps_toml(data: dict) -> str:
    """``data`` as TOML text (tomli-w; multi-line arrays are not used)."""
    import tomli_w

    return tomli_w.dumps(data)
