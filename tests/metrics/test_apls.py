"""APLS over distance blocks (bounded memory) equals the all-pairs form."""

import networkx as nx
import numpy as np
import pytest

from algt.metrics import apls as apls_module
from algt.metrics import graph_arrays
from algt.metrics.apls import apls


def _random_tree(rng, n_paths, per_path, jitter):
    g = nx.DiGraph()
    g.add_node(0, pos=np.array([128.0, 255.0]))
    for p in range(n_paths):
        heading = -np.pi / 2 + rng.uniform(-1.0, 1.0)
        xy, prev = np.array([128.0, 255.0]), 0
        for k in range(per_path):
            heading += rng.normal(0.0, jitter)
            xy = np.clip(xy + 9.0 * np.array([np.cos(heading), np.sin(heading)]), 0, 255)
            node = g.number_of_nodes()
            g.add_node(node, pos=xy.copy())
            g.add_edge(prev, node)
            prev = node
    if n_paths > 2:
        g.remove_edge(*next(iter(g.out_edges(1))))  # a piece that GT paths cannot reach
    return graph_arrays(g)


@pytest.mark.parametrize("seed", range(6))
def test_blocked_apls_equals_all_pairs(monkeypatch, seed):
    rng = np.random.default_rng(seed)
    gt = _random_tree(rng, 3, 25, 0.05)
    pred = _random_tree(rng, 6, 20, 0.15)
    want = apls(gt, pred)
    monkeypatch.setattr(apls_module, "BLOCK_ENTRIES", 97)  # blocks of a few rows, snapping in blocks too
    got = apls(gt, pred)
    assert 0.0 < want < 1.0
    assert got == pytest.approx(want, abs=1e-12)


def _fork(split_at=None):
    """Two lanes leaving node 0 through coincident nodes 1 and 2 (a fork drawn as two identical
    first edges), fed by a lane from the left; ``split_at``: an extra node inside edge 0 -> 2."""
    g = nx.DiGraph()
    for i, p in enumerate([(0, 0), (60, 0), (60, 0), (60, -200), (60, 200), (-200, 0)]):
        g.add_node(i, pos=np.array(p, dtype=np.float64))
    g.add_edges_from([(5, 0), (0, 1), (0, 2), (1, 3), (2, 4)])
    if split_at is not None:
        g.add_node(6, pos=np.array(split_at, dtype=np.float64))
        g.remove_edge(0, 2)
        g.add_edges_from([(0, 6), (6, 2)])
    return graph_arrays(g)


def test_apls_values_enumerates_the_reference_edge_orders():
    """A predicted node beside two identical GT edges splits the one met first in the
    reference's (random) edge order: two APLS values, both reached by random orders, and the
    enumeration finds exactly those; without the coincident edges there is one value."""
    gt, pred = _fork(), _fork(split_at=(30.0, 3.0))
    values = apls_module.apls_values(gt, pred)
    assert len(values) == 2 and values[1] - values[0] > 0.01
    drawn = {apls(gt, pred, order_seed=s) for s in range(8)}
    assert sorted(drawn) == pytest.approx(values, abs=1e-12)
    assert min(abs(apls(gt, pred) - v) for v in values) <= 1e-12
    distinct = graph_arrays(_to_graph(gt, move={2: (60.0, 0.5)}))
    assert len(apls_module.apls_values(distinct, pred)) == 1
    # an identical prediction: its nodes land on both coincident nodes, and which one each
    # renames depends on the order too (the golden case full-11-identical scores 0.992)
    same = apls_module.apls_values(gt, gt)
    assert len(same) == 3 and same[-1] < 1.0
    assert sorted({round(apls(gt, gt, order_seed=s), 12) for s in range(40)}) == pytest.approx(same, abs=1e-12)


def test_apls_values_refuses_beyond_its_budget():
    gt, pred = _fork(), _fork(split_at=(30.0, 3.0))
    with pytest.raises(apls_module.TooManyOrders, match="budget 1"):
        apls_module.apls_values(gt, pred, max_orders=1)


def _to_graph(arrays, move):
    g = nx.DiGraph()
    for i, p in enumerate(arrays.pos):
        g.add_node(i, pos=np.array(move.get(i, p), dtype=np.float64))
    g.add_edges_from(arrays.edges.tolist())
    return g
