"""INSTANCE.json (an abstract layering instance) and its result file, read and written.

Instance: ``{"components": [names], "collide": [[a, b], ...], "pins": [{"a": name,
"b": name, "crosses": [names]}]}``. Result: ``{"layers": {name: index from 0}, "count": m,
"pin_length": sum |layer(a) - layer(b)|, "optimal": bool, "seconds": t}``. Every problem
raises ``InputError(file, field, message)``; results are written atomically. Documented in
``docs/layering.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

from mechhw.design.layering import Instance, Result
from mechhw.errors import InputError
from mechhw.files.atomic import write_text
from mechhw.files.toml import read_json

INSTANCE_KEYS = {"components", "collide", "pins"}
PIN_KEYS = {"a", "b", "crosses"}


def instance_from_dict(data, file: str = "<instance>") -> Instance:
    """Validate a parsed INSTANCE.json and build the :class:`Instance`."""
    if not isinstance(data, dict):
        raise InputError(file, "", "expected a JSON object at the top level")
    unknown = sorted(set(data) - INSTANCE_KEYS)
    if unknown:
        raise InputError(file, unknown[0], f"unknown key; expected {', '.join(sorted(INSTANCE_KEYS))}")
    if "components" not in data:
        raise InputError(file, "components", "missing (a list of component names)")
    names = data["components"]
    if not isinstance(names, list) or not all(isinstance(n, str) and n for n in names):
        raise InputError(file, "components", "must be a list of non-empty strings")
    seen = set()
    for k, n in enumerate(names):
        if n in seen:
            raise InputError(file, f"components[{k}]", f"duplicate name {n!r}")
        seen.add(n)

    def ref(v, field):
        if not isinstance(v, str):
            raise InputError(file, field, f"expected a component name, got {json.dumps(v)}")
        if v not in seen:
            raise InputError(file, field, f"unknown component {v!r}")
        return v

    collide = data.get("collide", [])
    if not isinstance(collide, list):
        raise InputError(file, "collide", "must be a list of [a, b] pairs")
    pairs = []
    for k, p in enumerate(collide):
        if not isinstance(p, list) or len(p) != 2:
            raise InputError(file, f"collide[{k}]", "expected a pair [a, b]")
        a, b = ref(p[0], f"collide[{k}][0]"), ref(p[1], f"collide[{k}][1]")
        if a == b:
            raise InputError(file, f"collide[{k}]", f"{a!r} cannot collide with itself")
        pairs.append((a, b))
    pins_in = data.get("pins", [])
    if not isinstance(pins_in, list):
        raise InputError(file, "pins", "must be a list of {a, b, crosses} objects")
    pins = []
    for k, p in enumerate(pins_in):
        where = f"pins[{k}]"
        if not isinstance(p, dict):
            raise InputError(file, where, "expected an object {a, b, crosses}")
        bad = sorted(set(p) - PIN_KEYS)
        if bad:
            raise InputError(file, f"{where}.{bad[0]}", "unknown key; expected a, b, crosses")
        for key in ("a", "b"):
            if key not in p:
                raise InputError(file, f"{where}.{key}", "missing")
        a, b = ref(p["a"], f"{where}.a"), ref(p["b"], f"{where}.b")
        if a == b:
            raise InputError(file, where, f"a pin joins two different components, got {a!r} twice")
        cr = p.get("crosses", [])
        if not isinstance(cr, list):
            raise InputError(file, f"{where}.crosses", "must be a list of component names")
        cs = [ref(c, f"{where}.crosses[{j}]") for j, c in enumerate(cr)]
        for j, c in enumerate(cs):
            if c in (a, b):
                raise InputError(file, f"{where}.crosses[{j}]", f"{c!r} is an end of this pin")
        pins.append((a, b, cs))
    return Instance.from_names(names, pairs, pins)


def load_instance(path) -> Instance:
    """Read and validate an INSTANCE.json."""
    path = Path(path)
    return instance_from_dict(read_json(path), str(path))


def result_json(result: Result) -> str:
    """The result file's text (indented JSON, trailing newline)."""
    return json.dumps(result.as_dict(), indent=1) + "\n"


def save_result(result: Result, path) -> Path:
    """Write a result file atomically."""
    return write_text(path, result_json(result))
