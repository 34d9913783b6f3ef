"""The motion atlas on dask.distributed: exploration tasks on a cluster, merged deterministically.

The work is one task per (type, shard) (``design.atlas.explore_shard``); each task draws
from its own random stream, so its result depends only on the seed, the type and the shard.
The results are gathered and merged in task-key order (types in the order given, shards in
index order), never in order of arrival: the same seed and shard count give the same
database on one process, on a LocalCluster of any size or on a remote cluster.

dask is optional: ``pip install 'mechhw[atlas]'`` (``dask[distributed]``).
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import math
from typing import Callable

import numpy as np

from mechhw.design import atlas as design_atlas
from mechhw.design import database
from mechhw.errors import require

__all__ = ["cluster_client", "run_tasks", "task_keys", "build_atlas"]


def task_keys(types, shards: int, seed: int, tag: str = "") -> list[tuple[str, str, int]]:
    """(key, type, shard) of every task, in merge order. ``tag`` (a digest of the other build
    parameters) keeps two different builds on one cluster from sharing a key."""
    return [(f"mechhw-explore-{t}-s{seed}-{j}of{shards}{tag}", t, j) for t in types for j in range(shards)]


@contextlib.contextmanager
def cluster_client(scheduler: str | None = None, workers: int | None = None, processes: bool = True):
    """A dask.distributed Client: on the scheduler at ``scheduler`` (``tcp://host:8786``), or on
    a LocalCluster of ``workers`` single-threaded workers started here and closed on exit."""
    distributed = require("dask.distributed", "atlas")
    if scheduler:
        with distributed.Client(scheduler) as client:
            yield client
        return
    with distributed.LocalCluster(n_workers=int(workers or 1), threads_per_worker=1, processes=processes,
                                  dashboard_address=":0", silence_logs=logging.ERROR) as cluster, \
            distributed.Client(cluster) as client:
        yield client


def run_tasks(tasks, weights, kwargs: dict, client=None, progress: Callable[[int, str], None] | None = None,
              ship: dict | None = None):
    """Results of ``explore_shard`` for tasks [(key, type, shard)], as {key: TypeSamples}.

    ``ship``: what a task gets for a type name (a file-defined type's ParamType; default
    the name).
    ``client`` None runs them here one after another in key order. ``progress(n, type)``
    gets each finished task's accepted count (in arrival order: it is only a report).
    """
    shards = 1 + max((j for _, _, j in tasks), default=0)
    w = np.asarray(weights, float)
    ship = {} if ship is None else ship
    if client is None:
        out = {}
        for key, t, j in tasks:
            out[key] = design_atlas.explore_shard(ship.get(t, t), j, shards, w, **kwargs)
            if progress:
                progress(out[key].accepted, t)
        return out
    distributed = require("dask.distributed", "atlas")
    futures = {client.submit(design_atlas.explore_shard, ship.get(t, t), j, shards, w, key=key, pure=False,
                             **kwargs): (key, t) for key, t, j in tasks}
    out = {}
    for fut in distributed.as_completed(list(futures)):
        key, t = futures[fut]
        out[key] = fut.result()
        if progress:
            progress(out[key].accepted, t)
    return out


def build_atlas(types=None, max_per_type: int | None = 3000, seed: int = 0, radius: float = database.DEFAULT_RADIUS,
                metric=None, shards: int = 1, client=None, progress: Callable[[int, str], None] | None = None,
                **explore_kwargs) -> database.MotionDatabase:
    """Explore every type (default ``mechanisms.DATABASE_TYPES``; names or ``types.ParamType``
    s, ``database.resolve_types``) as ``shards`` tasks each, on ``client`` (a dask Client;
    None: here), and merge them in task order into one database.

    ``max_per_type`` None explores to saturation (the paper's "until no further samples
    could be found"); otherwise each shard stops at ceil(max_per_type / shards) curves and
    the merged type at max_per_type. ``shards == 1`` gives exactly ``database.build``.
    """
    from mechhw.design import metric as metric_mod

    typs = database.resolve_types(types)
    types = [t.name for t in typs]
    metric = metric or metric_mod.default_metric()
    cap = None if max_per_type is None else math.ceil(max_per_type / shards)
    kwargs = dict(max_curves=cap if cap is not None else 10**9, radius=radius, seed=seed, **explore_kwargs)
    if cap is None:
        kwargs.setdefault("max_probes", 10**12)
    plain = {k: v for k, v in sorted(kwargs.items()) if not callable(v)}
    digests = [t.digest for t in typs]  # two file types of one name but different contents: other keys
    tag = "-" + hashlib.sha1(repr((plain, np.asarray(metric.weights, float).tobytes(), digests)).encode()).hexdigest()[:10]
    tasks = task_keys(types, shards, seed, tag)
    ship = {t.name: database.shipped_arg(t) for t in typs}
    results = run_tasks(tasks, metric.weights, kwargs, client, progress, ship)
    merged = [design_atlas.merge_shards([results[k] for k, tt, _ in tasks if tt == t], metric.weights, radius,
                                    max_per_type) for t in types]
    return database.MotionDatabase.from_samples(merged, metric, radius, seed, {t.name: t for t in typs if t.source})
