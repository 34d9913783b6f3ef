"""`mechhw db build`: explore the mechanism types into a motion database NPZ (one atomic write).

``scheduler`` (an address) runs the exploration on that dask.distributed cluster; ``workers``
> 1 without one starts a LocalCluster of that many worker processes (or, without dask
installed, a process pool over types; with one shard per type both give the same database).
A type is a built-in name or a mechanism-type file (``*.toml``, docs/mechanism-types.md),
stored in the database with the file's text. ``saturate``: no cap on the curves; each type
stops when ``patience`` probe batches in a row add no curve (or after ``time_limit`` seconds,
unsaturated). See docs/atlas.md.
"""

from __future__ import annotations

import contextlib
import importlib.util
from pathlib import Path

from mechhw.design import database, mechanisms
from mechhw.errors import AssemblyError, InputError
from mechhw.files import database as dbfile
from mechhw.jobs import atlas
from mechhw.progress import bar

__all__ = ["build_database", "parse_types"]

DEFAULT_PATIENCE = 8  # probe batches in a row without a new curve: saturated


def parse_types(types) -> list | None:
    """Type arguments (names or ``*.toml`` files, each entry possibly comma-separated) as
    names and ``types.ParamType`` s; InputError naming the file and field, or ``--types``."""
    from mechhw.design import types as ty
    from mechhw.files.mechanism_type import load_type

    if not types:
        return None
    out = []
    for entry in types:
        for t in (x.strip() for x in str(entry).split(",")):
            if not t:
                continue
            if t.endswith(".toml") or Path(t).is_file():
                out.append(load_type(t))
            elif mechanisms.ALIASES.get(t, t) not in mechanisms.TYPES and t not in ty._REGISTERED:
                raise InputError("<command line>", "--types",
                                 f"unknown type {t!r}; known: {', '.join(mechanisms.TYPES)}, or a mechanism-type file")
            else:
                try:
                    ty.get(mechanisms.ALIASES.get(t, t))
                except KeyError as e:
                    raise InputError("<command line>", "--types", str(e.args[0])) from None
                out.append(mechanisms.ALIASES.get(t, t))
    names = [t if isinstance(t, str) else t.name for t in out]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise InputError("<command line>", "--types", f"a type given twice: {', '.join(twice)}")
    for t in out:
        if not isinstance(t, str):
            try:
                ty.register(t)
            except AssemblyError as e:
                raise InputError("<command line>", "--types", str(e)) from None
    return out or None


def build_database(types=None, max_per_type: int | None = 3000, workers: int = 2, seed: int = 0, radius=None, out=None,
                   progress: bool = True, metric_path=None, scheduler: str | None = None, shards: int = 1,
                   saturate: bool = False, patience: int = DEFAULT_PATIENCE, time_limit: float | None = None):
    """Build the database (``jobs.atlas.build_atlas``) with the metric of ``metric_path``
    (default: the shipped one) and write it to ``out`` (default: the user cache read by
    `mechhw synthesize`). ``types``: names and/or mechanism-type files (:func:`parse_types`).
    ``scheduler``: a dask scheduler address; ``workers``: LocalCluster size when no address
    is given; ``shards``: tasks per type (the same shards give the same database whatever
    runs them). ``saturate``: ``max_per_type`` is ignored, every type runs until
    ``patience`` probe batches in a row add no curve. ``time_limit``: seconds per type (per
    task with shards), after which it stops unsaturated. Returns (MotionDatabase, path written)."""
    if saturate:
        max_per_type = None
    if max_per_type is not None and max_per_type < 1:
        raise InputError("<command line>", "--max-per-type", "must be >= 1")
    if patience < 1:
        raise InputError("<command line>", "--patience", "must be >= 1")
    if time_limit is not None and not time_limit > 0:
        raise InputError("<command line>", "--time-limit", "must be > 0")
    if workers < 1:
        raise InputError("<command line>", "--workers", "must be >= 1")
    if shards < 1:
        raise InputError("<command line>", "--shards", "must be >= 1")
    types = parse_types(types)
    radius = database.DEFAULT_RADIUS if radius is None else radius
    if not radius > 0:
        raise InputError("<command line>", "--radius", "must be > 0")
    metric = None
    if metric_path is not None:
        from mechhw.files.metric import load_metric

        metric = load_metric(metric_path)
    n_types = len(types or mechanisms.DATABASE_TYPES)
    kw = dict(patience=patience * database.BATCH, time_limit=time_limit)
    with contextlib.ExitStack() as stack:
        b = stack.enter_context(bar(None if max_per_type is None else max_per_type * n_types, "db build")) \
            if progress else None
        report = (lambda n, t: b.update(n, t)) if b is not None else None
        client = _client(stack, scheduler, workers)
        if client is None and workers > 1 and shards == 1:  # no dask: the process pool, same result
            db = database.build(types, max_per_type=max_per_type, workers=workers, seed=seed, radius=radius,
                                metric=metric, progress=report, **kw)
        else:
            db = atlas.build_atlas(types, max_per_type=max_per_type, seed=seed, radius=radius, metric=metric,
                                   shards=shards, client=client, progress=report, **kw)
    path = Path(out) if out else dbfile.cache_path()
    dbfile.save_database(db, path)
    return db, path


def _client(stack, scheduler, workers):
    """A dask Client on ``scheduler``, or on a LocalCluster of ``workers`` (> 1) when dask is
    installed; None to run here (or in the process pool)."""
    if scheduler:
        return stack.enter_context(atlas.cluster_client(scheduler=scheduler))
    if workers > 1 and importlib.util.find_spec("distributed") is not None:
        return stack.enter_context(atlas.cluster_client(workers=workers))
    return None
