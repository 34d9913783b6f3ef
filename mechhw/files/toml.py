"""The one reader of text files (TOML, JSON, plain) and the TOML writer: errors name the file
(and the line of a syntax error)."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

from mechhw.errors import InputError

__all__ = ["dumps_toml", "read_json", "read_text", "read_toml"]


def read_text(path) -> str:
    """A UTF-8 text file's content; InputError naming the file on any failure to read it."""
    path = Path(path)
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(path, "", "no such file") from None
    except IsADirectoryError:
        raise InputError(path, "", "is a directory, not a file") from None
    except PermissionError:
        raise InputError(path, "", "permission denied") from None
    except UnicodeDecodeError:
        raise InputError(path, "", "not a UTF-8 text file") from None
    except OSError as e:
        raise InputError(path, "", f"cannot read: {e.strerror or e}") from None


def read_toml(path) -> dict:
    """A TOML file's tables as a dict; InputError naming the file on any failure."""
    text = read_text(path)
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise InputError(path, "", f"TOML syntax error: {e}") from None


def read_json(path):
    """A JSON file's content; InputError naming the file, and the line of a syntax error."""
    text = read_text(path)
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise InputError(path, f"line {e.lineno}", f"JSON syntax error at column {e.colno}: {e.msg}") from None


def dumps_toml(data: dict) -> str:
    """``data`` as TOML text (tomli-w; multi-line arrays are not used)."""
    import tomli_w

    return tomli_w.dumps(data)
