"""Print-profile TOML (format 1): read with errors naming file and field, write atomically.

A file holds ``format = 1``, an optional ``name`` and any of the fields of
``mechhw.design.printing.PrintProfile`` (lengths in mm); omitted fields keep the FDM
defaults. A character file may embed the same keys as a ``[print]`` table: pass that
table to ``print_profile_from_dict`` with ``where="print"``. Documented in
``docs/print-profile.md``.
"""

from __future__ import annotations

import dataclasses
import json
import math

from mechhw.design.printing import FIELD_DOCS, PrintProfile
from mechhw.errors import InputError
from mechhw.files.atomic import write_text
from mechhw.files.toml import read_toml

_TOP = {"format", "name", *FIELD_DOCS}


def load_print_profile(path) -> PrintProfile:
    """Read a print-profile TOML file (InputError naming the field on any problem)."""
    return print_profile_from_dict(read_toml(path), str(path))


def print_profile_from_dict(data: dict, file: str = "<print profile>", where: str = "",
                            require_format: bool = True) -> PrintProfile:
    """Validate a table of print-profile keys into a PrintProfile.

    ``where`` prefixes field names in errors (``print.pin_clearance``) when the table sits
    inside another file; ``require_format`` is False for such embedded tables.
    """
    def name(f: str) -> str:
        return f"{where}.{f}" if where else f

    if not isinstance(data, dict):
        raise InputError(file, where, "must be a table of print-profile fields")
    for k in data:
        if k not in _TOP or (k == "format" and not require_format):
            raise InputError(file, name(k), f"unknown field (expected one of: {', '.join(sorted(_TOP - {'format'}))})")
    if require_format:
        fmt = data.get("format")
        if fmt != 1 or isinstance(fmt, bool):
            raise InputError(file, name("format"), f"must be 1 (got {fmt!r})")
    values: dict = {}
    if "name" in data:
        if not isinstance(data["name"], str) or not data["name"]:
            raise InputError(file, name("name"), "must be a non-empty string")
        values["name"] = data["name"]
    for f in FIELD_DOCS:
        if f not in data:
            continue
        v = data[f]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(file, name(f), f"must be a finite number in mm, got {v!r}")
        values[f] = float(v)
    profile = PrintProfile(**values)
    problems = profile.problems()
    if problems:
        field, msg = problems[0]
        raise InputError(file, name(field), msg)
    return profile


def print_profile_toml(profile: PrintProfile) -> str:
    """The TOML text of a profile, every field with its documentation as a comment."""
    lines = ["# mechhw print profile (lengths in mm): see docs/print-profile.md", "format = 1",
             f"name = {_toml_str(profile.name)}", ""]
    for f, doc in FIELD_DOCS.items():
        lines.append(f"{f} = {getattr(profile, f)!r}  # {doc}")
    return "\n".join(lines) + "\n"


def save_print_profile(profile: PrintProfile, path) -> None:
    """Write a print-profile TOML atomically (a temporary file renamed over the target)."""
    problems = profile.problems()
    if problems:
        raise InputError(path, problems[0][0], problems[0][1])
    write_text(path, print_profile_toml(profile))


def _toml_str(s: str) -> str:
    return json.dumps(s, ensure_ascii=False)  # a JSON string is a valid TOML basic string


def profile_dict(profile: PrintProfile) -> dict:
    """The profile as a plain dict (for JSON reports)."""
    return dataclasses.asdict(profile)
