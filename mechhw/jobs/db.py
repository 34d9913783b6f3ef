"""`mechhw db build`: explore the mechanism types into a motion database NPZ (one atomic write)."""

from __future__ import annotations

from pathlib import Path

from mechhw.design import database, mechanisms
from mechhw.errors import InputError
from mechhw.files import database as dbfile

__all__ = ["build_database"]


def build_database(types=None, max_per_type: int = 3000, workers: int = 2, seed: int = 0, radius=None, out=None,
                   progress: bool = True, metric_path=None):
    """Build the database (``design.database.build``) with the metric of ``metric_path``
    (default: the shipped one) and write it to ``out`` (default: the user cache read by
    `mechhw synthesize`). Returns (MotionDatabase, path written)."""
    if max_per_type < 1:
        raise InputError("<command line>", "--max-per-type", "must be >= 1")
    if workers < 1:
        raise InputError("<command line>", "--workers", "must be >= 1")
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
    if progress:
        from mechhw.progress import bar

        with bar(max_per_type * n_types, "db build") as b:
            db = database.build(types, max_per_type=max_per_type, workers=workers, seed=seed, radius=radius,
                                metric=metric, progress=lambda n, t: b.update(n, t))
    else:
        db = database.build(types, max_per_type=max_per_type, workers=workers, seed=seed, radius=radius,
                            metric=metric)
    path = Path(out) if out else dbfile.cache_path()
    dbfile.save_database(db, path)
    return db, path
