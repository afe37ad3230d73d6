"""GEO/TOPO against a plain re-statement of the reference, and its compiled parts."""

import numpy as np
import pytest

from algt.metrics import GraphArrays
from algt.metrics.geo_topo import _greedy_count, _search, densify, geo_topo_metrics


def _reference_geo_topo(gt: GraphArrays, pred: GraphArrays):
    """The reference's GEO/TOPO as ../shared/golden/README.md describes it, with its own R-tree
    (``rtree``) and Python sets: slow and plain, for small graphs."""
    import rtree

    def point_graph(g):
        pg = densify(g)
        keys = [tuple(p) for p in pg.xy.tolist()]
        adjacency = {k: [] for k in keys}
        for a, b in pg.segments.tolist():
            if keys[b] not in adjacency[keys[a]]:
                adjacency[keys[a]].append(keys[b])
            if keys[a] not in adjacency[keys[b]]:
                adjacency[keys[b]].append(keys[a])
        return keys, adjacency

    def search(adjacency, start):
        visited, stack = set(), [(start, 0)]
        while stack:
            cur, depth = stack.pop()
            visited.add(cur)
            if depth >= 400:
                continue
            for nb in adjacency[cur]:
                if nb not in visited:
                    stack.append((nb, depth + np.sqrt((cur[0] - nb[0]) ** 2 + (cur[1] - nb[1]) ** 2)))
        return list(visited)

    def match(indexed, queried):
        idx = rtree.index.Index()
        for k, (x, y) in enumerate(indexed):
            idx.insert(k, (x - 1, y - 1, x + 1, y + 1))
        pairs = []
        for q, (x, y) in enumerate(queried):
            for k in idx.intersection((x - 8, y - 8, x + 8, y + 8)):
                d = (indexed[k][0] - x) ** 2 + (indexed[k][1] - y) ** 2
                if d < 64:
                    pairs.append((q, k, d))
        pairs.sort(key=lambda p: p[2])
        taken_q, taken_k, accepted = set(), set(), []
        for q, k, _ in pairs:
            if q not in taken_q and k not in taken_k:
                taken_q.add(q)
                taken_k.add(k)
                accepted.append((q, k))
        return accepted

    pred_keys, pred_adj = point_graph(pred)
    gt_keys, gt_adj = point_graph(gt)
    accepted = match(gt_keys, pred_keys)
    ps, rs = [], []
    for q, k in accepted[::10]:
        set_pred, set_gt = search(pred_adj, pred_keys[q]), search(gt_adj, gt_keys[k])
        inner = len(match(set_pred, set_gt))
        ps.append(inner / len(set_pred))
        rs.append(inner / len(set_gt))
    gp, gr = len(accepted) / len(pred_keys), len(accepted) / len(gt_keys)
    return {"geo_precision": gp, "geo_recall": gr, "topo_precision": gp * np.mean(ps),
            "topo_recall": gr * np.mean(rs)}


def _grid_graph(rng, lanes, step, jitter):
    """Horizontal and vertical lanes crossing (cycles), nodes on a lattice plus ``jitter``."""
    pos, edges = [], []
    for k in range(lanes):
        start = len(pos)
        offset = 40 + 60 * (k // 2)
        for t in range(20, 420, step):
            pos.append([t, offset] if k % 2 == 0 else [offset, t])
        edges += [[q, q + 1] for q in range(start, len(pos) - 1)]
    pos = np.array(pos, dtype=np.float64) + np.round(rng.normal(0, jitter, (len(pos), 2)) * 2) / 2
    return GraphArrays(pos, np.array(edges, dtype=np.int64))


@pytest.mark.parametrize("seed", range(6))
def test_equals_the_reference_on_graphs_with_cycles_and_ties(seed):
    """Lattice positions make equal distances everywhere; crossing lanes make cyclic point graphs;
    so every order the reference breaks ties by (R-trees, sets) decides the counts here."""
    rng = np.random.default_rng(seed)
    gt = _grid_graph(rng, 4 + seed % 3, 10 + seed, 0.0)
    pred = _grid_graph(rng, 4 + (seed + 1) % 3, 9 + seed, 1.0 + seed / 2)
    got, want = geo_topo_metrics(gt, pred), _reference_geo_topo(gt, pred)
    assert got == pytest.approx(want, abs=1e-12)
    assert 0 < got["topo_precision"] < 1 and 0 < got["geo_recall"] < 1


def test_no_match_within_8_px_gives_zero_geo_and_nan_topo():
    gt = GraphArrays.from_lists([[10.0, 10.0], [50.0, 10.0]], [[0, 1]])
    pred = GraphArrays.from_lists([[10.0, 30.0], [50.0, 30.0]], [[0, 1]])
    out = geo_topo_metrics(gt, pred)
    assert out["geo_precision"] == 0 and np.isnan(out["topo_precision"])


def test_greedy_count_matches_plain_loop():
    rng = np.random.default_rng(0)
    for _ in range(50):
        m = int(rng.integers(0, 200))
        a, b = rng.integers(0, 30, m), rng.integers(0, 40, m)
        taken_a, taken_b, want = set(), set(), []
        for k, (x, y) in enumerate(zip(a.tolist(), b.tolist())):
            if x not in taken_a and y not in taken_b:
                taken_a.add(x)
                taken_b.add(y)
                want.append(k)
        assert _greedy_count(a, b, 30, 40).tolist() == want


def test_search_pops_points_in_the_reference_order():
    """On a cyclic point graph a point can be pushed and expanded more than once."""
    rng = np.random.default_rng(4)
    pg = densify(_grid_graph(rng, 5, 12, 0.0))
    indptr, neighbours, lengths = pg.adjacency()
    for source in rng.integers(0, pg.num_points, 10).tolist():
        visited, popped, stack = set(), [], [(source, 0.0)]
        while stack:
            cur, depth = stack.pop()
            if cur not in visited:
                visited.add(cur)
                popped.append(cur)
            if depth >= 400:
                continue
            for k in range(indptr[cur], indptr[cur + 1]):
                if neighbours[k] not in visited:
                    stack.append((neighbours[k], depth + lengths[k]))
        seen = np.zeros(pg.num_points, dtype=bool)
        out = np.empty(pg.num_points, dtype=np.int64)
        count = _search(source, indptr, neighbours, lengths, seen, out)
        assert out[:count].tolist() == popped and seen.sum() == count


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
