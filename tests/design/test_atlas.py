"""The motion atlas on dask.distributed (``jobs.atlas``): same seed, same database, whatever runs it.

Independent truths: the single-process ``database.build`` (no dask) for one shard per type,
the in-process run of the same tasks for several shards, brute-force exact metric distances
for the Poisson-disk property of the merged shards.
"""

import numpy as np
import pytest

from mechhw.design import curves as cv
from mechhw.design import atlas as A
from mechhw.design import database as D
from mechhw.design.metric import default_metric

pytest.importorskip("dask.distributed")

from mechhw.jobs import atlas  # noqa: E402

TYPES = ["geared_fivebar_r2", "geared_slider_r-1"]
W = default_metric().weights


def _same(a, b):
    assert a.types == b.types
    np.testing.assert_array_equal(a.type_index, b.type_index)
    np.testing.assert_array_equal(a.params, b.params)
    np.testing.assert_array_equal(a.curves, b.curves)
    for t in a.types:
        for key in ("probes", "infeasible", "rejected", "accepted", "saturated"):
            assert a.stats[t][key] == b.stats[t][key], (t, key)


@pytest.fixture(scope="module")
def client():
    with atlas.cluster_client(workers=2, processes=False) as c:
        assert len(c.scheduler_info()["workers"]) == 2
        yield c


def test_one_shard_per_type_on_two_workers_equals_the_plain_build(client):
    ref = D.build(TYPES, max_per_type=80, workers=1, seed=3)
    got = atlas.build_atlas(TYPES, max_per_type=80, seed=3, client=client)
    _same(got, ref)


def test_shards_merge_the_same_on_a_cluster_and_here(client):
    here = atlas.build_atlas(TYPES, max_per_type=90, seed=5, shards=3)
    there = atlas.build_atlas(TYPES, max_per_type=90, seed=5, shards=3, client=client)
    _same(there, here)
    assert len(here) > 0
    # the merged type is a Poisson-disk set again: no two curves closer than the radius
    for t in TYPES:
        sel = here.select([t])
        d = cv.describe(here.curves[sel], here.anchors[sel])
        n = len(sel)
        ia, ib = np.triu_indices(n, 1)
        dist = np.sqrt(cv.squared_differences(d[ia], d[ib]) @ W)
        assert dist.min() >= here.radius


def test_merge_keeps_exactly_the_curves_no_earlier_shard_covers():
    """Brute force: a shard's curve is kept iff its exact distance to every curve kept from the
    earlier shards is at least the radius (small chunks, so several index tests per shard)."""
    parts = [A.explore_shard("geared_slider_r-1", j, 3, W, max_curves=150, seed=4) for j in range(3)]
    merged = A.merge_shards(parts, W, D.DEFAULT_RADIUS, chunk=40)
    anchor = D.ty.get("geared_slider_r-1").anchor
    kept, masks = [], []
    for s in parts:
        d = cv.describe(s.curves, anchor)
        ok = np.ones(s.accepted, bool)
        if kept:
            k = cv.Descriptors.concat(kept)
            ia, ib = np.meshgrid(np.arange(len(d)), np.arange(len(k)), indexing="ij")
            dist = np.sqrt(cv.squared_differences(d[ia.ravel()], k[ib.ravel()]) @ W).reshape(len(d), len(k))
            ok = dist.min(axis=1) >= D.DEFAULT_RADIUS
            assert 0 < ok.sum() < s.accepted  # the shards meet: some curves go, some stay
        kept.append(d[ok])
        masks.append(ok)
    truth = np.concatenate([s.params[ok] for s, ok in zip(parts, masks)])
    np.testing.assert_array_equal(merged.params, truth)
    assert merged.rejected == sum(s.rejected for s in parts) + sum(s.accepted for s in parts) - len(truth)


def test_shards_partition_the_box_and_have_their_own_streams():
    from mechhw.design import mechanisms as M

    mt = M.get(TYPES[0])
    boxes = [A.shard_box(TYPES[0], j, 4) for j in range(4)]
    assert boxes[0][0][0] == mt.lower[0] and boxes[-1][1][0] == mt.upper[0]
    for (lo1, hi1), (lo2, _) in zip(boxes, boxes[1:]):
        assert hi1[0] == lo2[0]
    a = A.explore_shard(TYPES[0], 1, 4, W, max_curves=20, seed=0)
    assert np.all((a.params[:, 0] >= boxes[1][0][0]) & (a.params[:, 0] <= boxes[1][1][0]))
    b = A.explore_shard(TYPES[0], 2, 4, W, max_curves=20, seed=0)
    assert not np.array_equal(a.params[:, 1:], b.params[:, 1:])


def test_task_keys_are_ordered_and_unique():
    keys = atlas.task_keys(TYPES, 3, seed=1)
    assert [(t, j) for _, t, j in keys] == [(t, j) for t in TYPES for j in range(3)]
    assert len({k for k, _, _ in keys}) == 6


def test_cli_db_build_on_a_scheduler_address(tmp_path, client):
    """`mechhw db build --scheduler ADDRESS` writes what the single-process build gives."""
    from mechhw.cli import main
    from mechhw.files import database as FD

    out = tmp_path / "db.npz"
    addr = client.scheduler.address
    assert main(["db", "build", "--types", TYPES[0], "--max-per-type", "30", "--scheduler", addr,
                 "--shards", "2", "--seed", "4", "--out", str(out)]) == 0
    ref = atlas.build_atlas([TYPES[0]], max_per_type=30, seed=4, shards=2)
    _same(FD.load_database(out), ref)


def test_a_file_defined_type_on_the_cluster_equals_the_plain_build(tmp_path, client):
    """A mechanism-type file explored in two shards on the cluster: the same database as the
    same tasks run here, and its text stored for the rebuild."""
    from pathlib import Path

    from mechhw.cli import main
    from mechhw.files import database as FD
    from mechhw.files.mechanism_type import load_type

    path = Path(__file__).resolve().parents[2] / "configs" / "mechanisms" / "stephenson_sixbar.toml"
    out = tmp_path / "db.npz"
    assert main(["db", "build", "--types", f"{TYPES[0]},{path}", "--max-per-type", "40", "--scheduler",
                 client.scheduler.address, "--shards", "2", "--seed", "6", "--out", str(out)]) == 0
    ref = atlas.build_atlas([TYPES[0], load_type(path)], max_per_type=40, seed=6, shards=2)
    got = FD.load_database(out)
    _same(got, ref)
    assert got.count("stephenson_sixbar") == 40
    assert got.definitions["stephenson_sixbar"].source == path.read_text()
