"""The emulated R-tree result order equals libspatialindex's own (the installed ``rtree``)."""

import numpy as np
import pytest

from algt.metrics._rstar import rtree_result_rank


def _rtree_rank(points):
    import rtree  # pinned: a missing install is a failure, not a skip

    idx = rtree.index.Index()
    for k, (x, y) in enumerate(points.tolist()):
        idx.insert(k, (x - 1, y - 1, x + 1, y + 1))
    lo, hi = points.min(axis=0) - 2, points.max(axis=0) + 2
    rank = np.empty(len(points), dtype=np.int64)
    rank[np.fromiter(idx.intersection((lo[0], lo[1], hi[0], hi[1])), dtype=np.int64)] = np.arange(len(points))
    return rank


def _lanes(rng, n, shuffle):
    """Points 2 px apart along a few crossing curves (the evaluator's densified lanes)."""
    t = np.repeat(np.arange(n // 4 + 1) * 2.0, 4)[:n]
    lane = np.tile(np.arange(4), n // 4 + 1)[:n]
    angle = lane * 0.9 + 0.3
    xy = np.stack([300 + t * np.cos(angle) + 20 * np.sin(t / 40), 300 + t * np.sin(angle)], axis=1)
    return xy[rng.permutation(n)] if shuffle else xy


@pytest.mark.parametrize("n", [1, 50, 100, 101, 102, 169, 400, 1500, 3000])
@pytest.mark.parametrize("kind", ["uniform", "lattice", "half_pixels", "lanes", "lanes_shuffled"])
def test_rank_equals_the_rtree_result_order(n, kind):
    rng = np.random.default_rng(n * 7 + len(kind))
    if kind == "uniform":
        points = rng.uniform(0, 1000, (n, 2))
    elif kind == "lattice":  # many equal distances and equal coordinates between points
        points = np.round(rng.uniform(0, 4 * np.sqrt(n) + 5, (n, 2)))
    elif kind == "half_pixels":
        points = np.round(rng.uniform(0, 2 * np.sqrt(n) + 5, (n, 2)) * 2) / 2
    else:
        points = _lanes(rng, n, shuffle=kind == "lanes_shuffled")
    assert rtree_result_rank(points).tolist() == _rtree_rank(points).tolist()


def test_rank_of_a_three_level_tree():
    """20000 points: the root's children are index nodes (least-enlargement descent, overflows of
    index nodes: their re-insertion and split; without index-level re-insertion this fails)."""
    for seed in (6, 7):
        rng = np.random.default_rng(seed)
        points = np.concatenate([rng.uniform(0, 3000, (10000, 2)), _lanes(rng, 10000, shuffle=True)])
        assert rtree_result_rank(points).tolist() == _rtree_rank(points).tolist()


def test_rank_of_no_points():
    assert rtree_result_rank(np.zeros((0, 2))).shape == (0,)
