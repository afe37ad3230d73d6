"""The tie machinery of GEO/TOPO: greedy matching, outcome enumeration, R-tree order."""

import itertools

import numpy as np
import pytest

from algt.metrics.geo_topo import _greedy_outcomes, _maximal_matchings, _rtree_rank, greedy_match


def _greedy_reference(pairs):
    taken_a, taken_b, out = set(), set(), []
    for k, (x, y) in enumerate(pairs):
        if x not in taken_a and y not in taken_b:
            taken_a.add(x)
            taken_b.add(y)
            out.append(k)
    return out


def test_greedy_match_matches_plain_loop():
    rng = np.random.default_rng(0)
    for _ in range(50):
        m = int(rng.integers(0, 200))
        a, b = rng.integers(0, 30, m), rng.integers(0, 40, m)
        assert greedy_match(a, b, 30, 40).tolist() == _greedy_reference(list(zip(a, b)))


def test_maximal_matchings_are_all_greedy_outcomes():
    rng = np.random.default_rng(1)
    for _ in range(30):
        k = int(rng.integers(1, 6))
        a, b = rng.integers(0, 3, k).tolist(), rng.integers(0, 3, k).tolist()
        by_orders = set()
        for perm in itertools.permutations(range(k)):
            acc = _greedy_reference([(a[p], b[p]) for p in perm])
            by_orders.add(tuple(sorted(perm[q] for q in acc)))
        assert set(map(tuple, _maximal_matchings(a, b, 1000))) == by_orders


@pytest.mark.parametrize("check_b", [False, True])
def test_greedy_outcomes_exact_means_every_tie_order_agrees(check_b):
    """When the enumeration says "exact", every allowed reordering of ties gives that count."""
    rng = np.random.default_rng(2 + check_b)
    exact_seen = inexact_seen = 0
    for _ in range(150):
        m = int(rng.integers(2, 9))
        r = np.sort(rng.integers(0, 3, m)).astype(float)
        a, b = rng.integers(0, 4, m), rng.integers(0, 4, m)
        if not check_b:  # side a is in its true order within each tie group
            order = np.lexsort((a, r))
            a, b, r = a[order], b[order], r[order]
        exact, count, accepted = _greedy_outcomes(a, b, r, 4, 4, check_b, len)
        counts = set()
        groups = [np.flatnonzero(r == v) for v in np.unique(r)]
        for perms in itertools.product(*(itertools.permutations(g) for g in groups)):
            if not check_b and any(np.any(np.diff(a[list(p)]) < 0) for p in perms):
                continue
            order = np.concatenate(perms)
            counts.add(len(greedy_match(a[order], b[order], 4, 4)))
        if exact:
            exact_seen += 1
            assert counts == {count} and len(accepted) == count
        else:
            inexact_seen += 1
    assert exact_seen and inexact_seen


def test_rtree_rank_small_sets_are_insertion_order():
    import rtree  # pinned: a missing install is a failure, not a skip
    rng = np.random.default_rng(3)
    for n in (1, 7, 100, 101, 180):
        points = rng.uniform(0, 256, (n, 2))
        idx = rtree.index.Index()
        for k, (x, y) in enumerate(points.tolist()):
            idx.insert(k, (x - 1, y - 1, x + 1, y + 1))
        order = list(idx.intersection((-10, -10, 300, 300)))
        rank = np.empty(n, dtype=np.int64)
        rank[order] = np.arange(n)
        assert _rtree_rank(points).tolist() == rank.tolist()


def test_densify_many_keeps_graphs_apart():
    from algt.metrics import GraphArrays
    from algt.metrics.geo_topo import densify, densify_many

    g = GraphArrays.from_lists([[10.5, 20.0], [40.0, 20.0], [40.0, 60.25], [10.9, 20.7]],
                               [[0, 1], [1, 2], [3, 1]])
    shifted = GraphArrays(g.pos + 3.0, g.edges)
    empty = GraphArrays.from_lists([[1.0, 1.0]], [])
    single = densify(g)
    assert single.num_points > 10 and single.segments.max() == single.num_points - 1
    out = densify_many([g, empty, g, shifted])
    assert out[1].num_points == 0
    for pg, ref in ((out[0], single), (out[2], single)):
        assert np.array_equal(pg.xy, ref.xy) and np.array_equal(pg.segments, ref.segments)
    assert np.array_equal(out[3].segments, single.segments)
    assert np.allclose(out[3].xy, single.xy + 3.0, atol=1.0)


def test_topo_in_blocks_of_sources_is_the_same_as_in_one():
    """TOPO's reach sets are computed for a block of sources at a time (bounded memory); the
    blocks change nothing, also with cycles and ties."""
    import algt.metrics.geo_topo as geo_topo
    from algt.metrics import GraphArrays

    rng = np.random.default_rng(3)
    pos, edges = [], []
    for k in range(4):  # two horizontal and two vertical lanes crossing: a graph with cycles
        start = len(pos)
        for t in range(0, 300, 9):
            pos.append([t, 60 + 150 * k] if k < 2 else [60 + 150 * (k - 2), t])
        edges += [[start + q, start + q + 1] for q in range(len(pos) - start - 1)]
    pos = np.array(pos, dtype=np.float64)
    gt = GraphArrays(pos, np.array(edges))
    pred = GraphArrays(np.round(pos + rng.normal(0, 2.0, pos.shape)), np.array(edges[::2] + [[0, 40], [35, 80]]))
    whole = geo_topo.geo_topo_metrics(gt, pred)
    calls = []
    original = geo_topo.reach_sets

    def counting(graphs, sources):
        calls.append(len(sources[0]))
        return original(graphs, sources)

    saved = geo_topo._TOPO_BLOCK_ENTRIES
    try:
        geo_topo.reach_sets = counting
        geo_topo._TOPO_BLOCK_ENTRIES = 3 * (len(pos) * 8)  # a few sources per block
        blocked = geo_topo.geo_topo_metrics(gt, pred)
    finally:
        geo_topo.reach_sets, geo_topo._TOPO_BLOCK_ENTRIES = original, saved
    assert len(calls) > 3 and whole["topo_precision"] > 0
    assert blocked == whole
