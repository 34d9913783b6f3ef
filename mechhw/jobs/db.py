"""`mechhw db build`: explore the mechanism types into a motion database NPZ (one atomic write).

``scheduler`` (an address) runs the exploration on that dask.distributed cluster; ``workers``
> 1 without one starts a LocalCluster of that many worker processes (or, without dask
installed, a process pool over types; with one shard per type both give the same database).
See docs/atlas.md.
"""

from __future__ import annotations

import contextlib
import importlib.util
from pathlib import Path

from mechhw.design import database, mechanisms
from mechhw.errors import InputError
from mechhw.files import database as dbfile
from mechhw.jobs import atlas
from mechhw.progress import bar

__all__ = ["build_database"]


def build_database(types=None, max_per_type: int = 3000, workers: int = 2, seed: int = 0, radius=None, out=None,
                   progress: bool = True, metric_path=None, scheduler: str | None = None, shards: int = 1):
    """Build the database (``jobs.atlas.build_atlas``) with the metric of ``metric_path``
    (default: the shipped one) and write it to ``out`` (default: the user cache read by
    `mechhw synthesize`). ``scheduler``: a dask scheduler address; ``workers``: LocalCluster
    size when no address is given; ``shards``: tasks per type (the same shards give the same
    database whatever runs them). Returns (MotionDatabase, path written)."""
    if max_per_type < 1:
        raise InputError("<command line>", "--max-per-type", "must be >= 1")
    if workers < 1:
        raise InputError("<command line>", "--workers", "must be >= 1")
    if shards < 1:
        raise InputError("<command line>", "--shards", "must be >= 1")
    for t in types or []:
        if mechanisms.ALIASES.get(t, t) not in mechanisms.TYPES:
            raise InputError("<command line>", "--types", f"unknown type {t!r}; known: {', '.join(mechanisms.TYPES)}")
    radius = database.DEFAULT_RADIUS if radius is None else radius
    if not radius > 0:
        raise InputError("<command line>", "--radius", "must be > 0")
    metric = None
    if metric_path is not None:
        from mechhw.files.metric import load_metric

        metric = load_metric(metric_path)
    n_types = len(types or mechanisms.DATABASE_TYPES)
    with contextlib.ExitStack() as stack:
        b = stack.enter_context(bar(max_per_type * n_types, "db build")) if progress else None
        report = (lambda n, t: b.update(n, t)) if b is not None else None
        client = _client(stack, scheduler, workers)
        if client is None and workers > 1 and shards == 1:  # no dask: the process pool, same result
            db = database.build(types, max_per_type=max_per_type, workers=workers, seed=seed, radius=radius,
                                metric=metric, progress=report)
        else:
            db = atlas.build_atlas(types, max_per_type=max_per_type, seed=seed, radius=radius, metric=metric,
                                   shards=shards, client=client, progress=report)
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
