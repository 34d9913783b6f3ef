"""The motion database file: NPZ, no pickle (``allow_pickle=False``), ``format = 1``.

Keys: format, kind, types (T,) str, type_index (B,), params (B, kmax), curves (B, n, 2) mm,
anchors (B, 2) mm, weights (8,), radius, metric_version, seed, stat_<key> (T,) per type,
type_source (T,) str: the mechanism-type file's text of a type defined in a file ("" for a
built-in type), so the database rebuilds it with no other file, and type_sha256 (T,) str
its hash (checked on load), and unless written compact desc_* / shape_*
(``curves.Descriptors.to_arrays``).
"""

from __future__ import annotations

import io
import os
import zipfile
import zlib
from importlib import resources
from pathlib import Path

import numpy as np

from mechhw.design import curves as cv
from mechhw.design.database import FORMAT, KIND, SHIPPED, DatabaseError, MotionDatabase
from mechhw.errors import InputError
from mechhw.files.atomic import write_bytes

__all__ = ["cache_path", "default_database", "load_database", "save_database", "shipped_path", "to_bytes"]

_STAT_KEYS = ("probes", "infeasible", "rejected", "accepted", "seconds", "saturated", "batches", "peak_bytes",
              "recent_probes", "recent_added", "frontier")
_NEED = ("format", "types", "type_index", "params", "curves", "anchors", "weights", "radius")


def to_bytes(db: MotionDatabase, compact: bool = False) -> bytes:
    """The NPZ file content. ``compact``: float32 curves and no descriptors (recomputed on
    load; the shipped database uses it to stay small)."""
    arr = dict(format=np.int64(FORMAT), kind=np.str_(KIND), types=np.array(db.types, dtype=str),
               type_index=db.type_index.astype(np.int32), params=db.params,
               curves=db.curves.astype(np.float32 if compact else np.float64), anchors=db.anchors,
               weights=np.asarray(db.weights, float), radius=np.float64(db.radius),
               metric_version=np.int64(db.metric_version), seed=np.int64(db.seed))
    for key in _STAT_KEYS:
        arr["stat_" + key] = np.array([db.stats.get(t, {}).get(key, 0) for t in db.types], dtype=float)
    defs = getattr(db, "definitions", {})
    arr["type_source"] = np.array([defs[t].source if t in defs else "" for t in db.types] or [""], dtype=str)[:len(db.types)]
    arr["type_sha256"] = np.array([defs[t].digest if t in defs else "" for t in db.types] or [""], dtype=str)[:len(db.types)]
    if not compact:
        arr.update(db.descriptors.to_arrays("desc_"))
        arr.update(db.shape.to_arrays("shape_"))
    buf = io.BytesIO()
    (np.savez_compressed if compact else np.savez)(buf, **arr)
    return buf.getvalue()


def save_database(db: MotionDatabase, path, compact: bool = False) -> Path:
    """Write ``db`` as NPZ atomically (a half-written file never replaces a good one)."""
    return write_bytes(path, to_bytes(db, compact))


def _array(z, path, key: str, ndim: int, dtype=float):
    try:
        a = np.asarray(z[key]).astype(dtype, copy=False)
    except (ValueError, TypeError):
        raise InputError(path, key, f"expected {dtype.__name__} values") from None
    if a.ndim != ndim:
        raise InputError(path, key, f"expected a {ndim}-d array, got shape {a.shape}")
    return a


def load_database(path, mmap: bool = False) -> MotionDatabase:
    """Read a database NPZ written by :func:`save_database`; InputError naming the key.

    ``mmap``: the large arrays of an uncompressed file (not ``compact``) are read-only memory
    maps of the file instead of copies in memory: pages are read when touched, so a query
    that aligns 5 curves reads 5 curves, and a descriptor set it does not use stays on disk.
    """
    try:
        z = _Mapped(path) if mmap else np.load(path, allow_pickle=False)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as e:
        raise InputError(path, "", f"cannot read a motion database: {e}") from None
    if not isinstance(z, (np.lib.npyio.NpzFile, _Mapped)):
        raise InputError(path, "", "not an NPZ archive (a single .npy array)")
    try:
        with z:
            return _from_npz(z, path)
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error) as e:  # a damaged member
        raise InputError(path, "", f"cannot read a motion database: {e}") from None


class _Mapped:
    """The members of an NPZ as read-only memory maps where they are stored uncompressed and
    large (``np.savez`` stores them), read normally otherwise. Used like ``np.load``'s NpzFile."""

    _SMALL = 1 << 16  # bytes: read small members whole

    def __init__(self, path):
        self.path = str(path)
        self._zip = zipfile.ZipFile(self.path)
        self.files = [n[:-4] for n in self._zip.namelist() if n.endswith(".npy")]

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self._zip.close()

    def __getitem__(self, key):
        info = self._zip.getinfo(key + ".npy")
        if info.compress_type == zipfile.ZIP_STORED and info.file_size > self._SMALL:
            with open(self.path, "rb") as fh:
                fh.seek(info.header_offset)
                head = fh.read(30)  # the zip local file header: name and extra field lengths at 26
                fh.seek(info.header_offset + 30 + int.from_bytes(head[26:28], "little")
                        + int.from_bytes(head[28:30], "little"))
                version = np.lib.format.read_magic(fh)
                read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                shape, fortran, dtype = read(fh)
                offset = fh.tell()
            if not dtype.hasobject:
                return np.memmap(self.path, dtype=dtype, mode="r", offset=offset, shape=shape,
                                 order="F" if fortran else "C")
        with self._zip.open(info) as fh:
            return np.lib.format.read_array(fh, allow_pickle=False)


def _from_npz(z, path) -> MotionDatabase:
    """The MotionDatabase of an open NPZ archive, every key checked."""
    keys = set(z.files)
    missing = [k for k in _NEED if k not in keys]
    if missing:
        raise InputError(path, ", ".join(missing), "missing in the motion database")
    try:
        fmt = int(z["format"])
    except (ValueError, TypeError):
        raise InputError(path, "format", "expected an integer") from None
    if fmt != FORMAT:
        raise InputError(path, "format", f"expected {FORMAT}, got {fmt}")
    types = tuple(str(t) for t in np.atleast_1d(z["types"]))
    ti = _array(z, path, "type_index", 1, int)
    params = _array(z, path, "params", 2)
    curves = _array(z, path, "curves", 3)
    anchors = _array(z, path, "anchors", 2)
    weights = _array(z, path, "weights", 1)
    B = len(ti)
    for key, a in (("params", params), ("curves", curves), ("anchors", anchors)):
        if len(a) != B:
            raise InputError(path, key, f"{len(a)} rows for {B} entries of type_index")
    if curves.shape[2] != 2 or anchors.shape[1] != 2:
        raise InputError(path, "curves" if curves.shape[2] != 2 else "anchors", "expected 2-d points (x, y)")
    if B and (ti.min() < 0 or ti.max() >= len(types)):
        raise InputError(path, "type_index", f"indices must be in 0 .. {len(types) - 1}")
    if not (np.isfinite(curves).all() and np.isfinite(anchors).all()):
        raise InputError(path, "curves", "non-finite values")
    if weights.shape != (len(cv.FEATURE_NAMES) + len(cv.INDICATOR_NAMES),) or (weights < 0).any():
        raise InputError(path, "weights", "expected the 8 metric weights >= 0")
    radius = float(z["radius"])
    if not radius > 0:
        raise InputError(path, "radius", f"must be > 0, got {radius}")
    definitions = _definitions(z, path, types) if "type_source" in keys else {}
    stats = {t: {k: (bool(z["stat_" + k][i]) if k == "saturated" else
                     float(z["stat_" + k][i]) if k == "seconds" else int(z["stat_" + k][i]))
                 for k in _STAT_KEYS if "stat_" + k in keys} for i, t in enumerate(types)}
    try:
        desc = cv.Descriptors.from_arrays(z, "desc_") if "desc_features" in keys else None
        shape = cv.Descriptors.from_arrays(z, "shape_") if "shape_features" in keys else None
    except KeyError as e:
        raise InputError(path, str(e.args[0]), "missing in the motion database") from None
    return MotionDatabase(types, ti, params, curves, anchors, weights, radius,
                          int(z["metric_version"]) if "metric_version" in keys else 1,
                          int(z["seed"]) if "seed" in keys else 0, stats, desc, shape, definitions)


def _definitions(z, path, types) -> dict:
    """The file-defined types stored in the archive, rebuilt from their text and checked
    against their hash and name."""
    import hashlib

    from mechhw.errors import AssemblyError
    from mechhw.files.mechanism_type import type_from_text

    src = [str(x) for x in np.atleast_1d(z["type_source"])]
    sha = [str(x) for x in np.atleast_1d(z["type_sha256"])] if "type_sha256" in z.files else [""] * len(src)
    if len(src) != len(types) or len(sha) != len(types):
        raise InputError(path, "type_source", f"{len(src)} entries for {len(types)} types")
    out = {}
    for name, text, h in zip(types, src, sha):
        if not text:
            continue
        if hashlib.sha256(text.encode()).hexdigest() != h:
            raise InputError(path, "type_sha256", f"type {name}: the stored definition does not match its hash")
        typ = type_from_text(text, f"{path} (type {name})")
        if typ.name != name:
            raise InputError(path, "type_source", f"the definition stored for {name} names the type {typ.name}")
        try:
            from mechhw.design.types import register

            out[name] = register(typ)
        except AssemblyError as e:
            raise InputError(path, "type_source", str(e)) from None
    return out


def cache_path() -> Path:
    """Where ``mechhw db build`` writes the full database by default (XDG cache)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "mechhw" / f"motion_db_v{FORMAT}.npz"


def shipped_path() -> Path:
    """The small database shipped in the package (``mechhw/data/motion_db.npz``)."""
    return Path(str(resources.files("mechhw") / "data" / SHIPPED))


_DEFAULT: dict = {}


def default_database() -> MotionDatabase:
    """The user's full database (``cache_path()``) if built, else the small shipped one.

    Loaded once per file version (path and modification time).
    """
    for p in (cache_path(), shipped_path()):
        if p.exists():
            key = (str(p), p.stat().st_mtime)
            if key not in _DEFAULT:
                _DEFAULT.clear()
                _DEFAULT[key] = load_database(p)
            return _DEFAULT[key]
    raise DatabaseError("no motion database: run `mechhw db build` (writes " + str(cache_path()) + ")")
