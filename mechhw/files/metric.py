"""Metric and labelled-pairs files (JSON, format 1; docs/metric.md): read, validate, write.

Every problem raises ``InputError(file, field, message)`` naming the field, e.g.
``pairs.json: pairs[3].label: expected 'similar' or 'dissimilar'``. Writes are atomic.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from mechhw.design import curves as cv
from mechhw.design.metric import FORMAT, NAMES, THRESHOLDS, Metric, PairSet
from mechhw.errors import InputError
from mechhw.files.atomic import write_text
from mechhw.files.toml import read_json

__all__ = ["load_metric", "load_pairs", "metric_from_json", "metric_to_json", "pairs_from_json",
           "pairs_to_json", "pairs_text", "read_json", "save_metric", "save_pairs"]


def _fail(file, fld, msg):
    raise InputError(file, fld, msg)


# ----- metric ---------------------------------------------------------------------------------
def metric_to_json(metric: Metric) -> dict:
    """The metric file content (format 1)."""
    return {
        "format": FORMAT,
        "kind": "mechhw curve metric",
        "version": int(metric.version),
        "names": list(metric.names),
        "weights": [float(x) for x in metric.weights],
        "gamma": float(metric.gamma),
        "k_reg": float(metric.k_reg),
        "n_samples": int(metric.n_samples),
        "thresholds": [t * float(metric.gamma) for t in THRESHOLDS],
        "info": metric.info,
    }


def metric_from_json(data, file="<metric>") -> Metric:
    """Validate a parsed metric file; raises InputError naming the field."""
    if not isinstance(data, dict):
        _fail(file, "", "expected a JSON object")
    if data.get("format") != FORMAT:
        _fail(file, "format", f"expected {FORMAT}, got {data.get('format')!r}")
    names = data.get("names")
    if not isinstance(names, list) or names != list(NAMES):
        _fail(file, "names", f"expected {list(NAMES)}")
    try:
        w = np.asarray(data["weights"], dtype=float)
    except (KeyError, TypeError, ValueError):
        _fail(file, "weights", f"expected a list of {len(NAMES)} numbers")
    if w.shape != (len(NAMES),) or not np.isfinite(w).all() or (w < 0).any():
        _fail(file, "weights", f"expected {len(NAMES)} finite numbers >= 0")
    out = {}
    for key, kind, ok, need in (("gamma", float, lambda v: v > 0, "> 0"),
                                ("k_reg", float, lambda v: v >= 0, ">= 0"),
                                ("version", int, lambda v: v >= 1 and v == int(v), "an integer >= 1"),
                                ("n_samples", int, lambda v: v >= 4 and v == int(v), "an integer >= 4")):
        v = data.get(key, getattr(Metric, key, None))
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or not ok(v):
            _fail(file, key, f"expected {need}, got {v!r}")
        out[key] = kind(v)
    info = data.get("info", {})
    if not isinstance(info, dict):
        _fail(file, "info", "expected an object")
    return Metric(w, info=dict(info), **out)


def load_metric(path) -> Metric:
    """Read a metric JSON file (InputError on a malformed one)."""
    return metric_from_json(read_json(path), path)


def save_metric(metric: Metric, path) -> Path:
    """Write a metric JSON file atomically (a half-written file never replaces a good one)."""
    return write_text(path, json.dumps(metric_to_json(metric), indent=1) + "\n")


# ----- labelled pairs -------------------------------------------------------------------------
def pairs_to_json(pairs: PairSet, decimals: int = 3) -> dict:
    """Pairs file content (format 1), curves stored once and referenced by index."""
    curves = []
    tags = pairs.meta.get("tags")
    for i, c in enumerate(pairs.curves):
        entry = {"points": np.round(c, decimals).tolist(), "anchor": np.round(pairs.anchors[i], decimals).tolist()}
        if tags:
            entry.update(tags[i])
        curves.append(entry)
    meta = {k: v for k, v in pairs.meta.items() if k != "tags"}
    return {"format": FORMAT, "kind": "mechhw metric pairs", **meta, "curves": curves,
            "pairs": [{"a": int(a), "b": int(b), "label": "similar" if s else "dissimilar"}
                      for (a, b), s in zip(pairs.pairs, pairs.similar)]}


def _parse_curve(obj, file, where):
    if not isinstance(obj, dict) or "points" not in obj:
        _fail(file, where, "expected an object with 'points' (list of [x, y]) and 'anchor'")
    try:
        pts = np.asarray(obj["points"], dtype=float)
    except (TypeError, ValueError):
        _fail(file, where + ".points", "expected a list of [x, y] number pairs")
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or len(pts) < 3:
        _fail(file, where + ".points", f"expected >= 3 points of 2 or 3 coordinates, got shape {pts.shape}")
    if not np.isfinite(pts).all():
        _fail(file, where + ".points", "contains a non-finite number")
    try:
        anc = np.asarray(obj.get("anchor", [0.0] * pts.shape[1]), dtype=float)
    except (TypeError, ValueError):
        _fail(file, where + ".anchor", "expected [x, y]")
    if anc.shape != (pts.shape[1],) or not np.isfinite(anc).all():
        _fail(file, where + ".anchor", f"expected {pts.shape[1]} finite numbers")
    if not np.ptp(pts, axis=0).max() > 0:
        _fail(file, where + ".points", "all points coincide: the curve has no extent")
    if pts.shape[1] == 3:
        p2, a2, _ = cv.project_to_plane(pts, anc)
        return p2, a2
    return pts, anc


def pairs_from_json(data, file="<pairs>") -> PairSet:
    """Validate a parsed pairs file (schema: docs/metric.md); raises InputError naming the field."""
    if not isinstance(data, dict):
        _fail(file, "", "expected a JSON object with 'pairs'")
    if data.get("format", FORMAT) != FORMAT:
        _fail(file, "format", f"expected {FORMAT}, got {data.get('format')!r}")
    table = data.get("curves", [])
    if not isinstance(table, list):
        _fail(file, "curves", "expected a list of curve objects")
    curves, anchors = [], []
    for i, obj in enumerate(table):
        p, a = _parse_curve(obj, file, f"curves[{i}]")
        curves.append(p)
        anchors.append(a)
    raw = data.get("pairs")
    if not isinstance(raw, list) or not raw:
        _fail(file, "pairs", "expected a non-empty list of {a, b, label}")
    pairs, similar = [], []
    for k, pr in enumerate(raw):
        where = f"pairs[{k}]"
        if not isinstance(pr, dict):
            _fail(file, where, "expected an object {a, b, label}")
        ends = []
        for side in ("a", "b"):
            ref = pr.get(side)
            if isinstance(ref, bool) or ref is None:
                _fail(file, f"{where}.{side}", "missing: a curve index or an inline curve object")
            if isinstance(ref, int):
                if not 0 <= ref < len(table):
                    have = f"0..{len(table) - 1}" if table else "none: the file has no 'curves' list"
                    _fail(file, f"{where}.{side}", f"curve index {ref} out of range ({have})")
                ends.append(ref)
            else:
                p, a = _parse_curve(ref, file, f"{where}.{side}")
                curves.append(p)
                anchors.append(a)
                ends.append(len(curves) - 1)
        label = pr.get("label")
        if label not in ("similar", "dissimilar"):
            _fail(file, f"{where}.label", f"expected 'similar' or 'dissimilar', got {label!r}")
        pairs.append(ends)
        similar.append(label == "similar")
    meta = {k: data[k] for k in ("description", "unit", "generator") if k in data}
    return PairSet(curves, np.asarray(anchors, float).reshape(-1, 2), np.asarray(pairs, int),
                   np.asarray(similar, bool), meta)


def load_pairs(path) -> PairSet:
    """Read a labelled-pairs JSON file (InputError on a malformed one)."""
    return pairs_from_json(read_json(path), path)


def pairs_text(pairs: PairSet, decimals: int = 3) -> str:
    """The pairs file as text: one curve or pair per line."""
    data = pairs_to_json(pairs, decimals)
    head = {k: v for k, v in data.items() if k not in ("curves", "pairs")}
    lines = ["{"] + [f" {json.dumps(k)}: {json.dumps(v)}," for k, v in head.items()]
    for key in ("curves", "pairs"):
        rows = [json.dumps(r, separators=(",", ":")) for r in data[key]]
        lines.append(f' "{key}": [\n  ' + ",\n  ".join(rows) + "\n ]" + ("," if key == "curves" else ""))
    lines.append("}")
    return "\n".join(lines) + "\n"


def save_pairs(pairs: PairSet, path, decimals: int = 3) -> Path:
    """Write a labelled-pairs JSON file (format 1) atomically."""
    return write_text(path, pairs_text(pairs, decimals))
