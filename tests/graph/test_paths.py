import networkx as nx
import numpy as np
import pytest

from algt.graph.paths import graph_paths_points, maximal_paths, split_nodes


def _graph(edges, n=None, positions=None):
    g = nx.DiGraph()
    nodes = range(n if n is not None else max(max(e) for e in edges) + 1)
    for i in nodes:
        g.add_node(i, pos=np.array(positions[i] if positions else [float(i), float(i)]))
    g.add_edges_from(edges)
    return g


def test_every_root_to_leaf_path_of_the_real_graphs(real_graphs):
    counts = {}
    for g in real_graphs:
        paths = maximal_paths(g)
        roots = [n for n in g if g.in_degree(n) == 0]
        leaves = [n for n in g if g.out_degree(n) == 0]
        expected = {tuple(p) for r in roots for l in leaves for p in nx.all_simple_paths(g, r, l)}
        expected |= {(r,) for r in roots if r in leaves}
        assert {tuple(p) for p in paths} == expected
        assert len(paths) == len(expected)
        if nx.number_weakly_connected_components(g) == 1:
            counts[len(paths)] = counts.get(len(paths), 0) + 1
    # the real statistics of ../shared/README.md (one-component graphs only here)
    assert max(counts, key=counts.get) == 2


def test_forest_gives_paths_from_each_root():
    g = _graph([(0, 1), (1, 2), (3, 4)])
    assert sorted(maximal_paths(g)) == [[0, 1, 2], [3, 4]]


def test_merge_is_traversed_from_both_sides():
    g = _graph([(0, 1), (0, 2), (1, 3), (2, 3), (3, 4)])
    assert sorted(maximal_paths(g)) == [[0, 1, 3, 4], [0, 2, 3, 4]]
    assert split_nodes(g) == [0]


def test_cycle_with_tail_terminates_and_cuts_the_cycle():
    g = _graph([(0, 1), (1, 2), (2, 1), (2, 3)])
    paths = maximal_paths(g)
    assert [0, 1, 2, 3] in paths
    assert all(len(set(p)) == len(p) for p in paths)


def test_pure_cycle_starts_at_node_nearest_the_ego():
    positions = {0: [10.0, 10.0], 1: [120.0, 250.0], 2: [50.0, 50.0]}
    g = _graph([(0, 1), (1, 2), (2, 0)], n=3, positions=positions)
    assert maximal_paths(g) == [[1, 2, 0]]


def test_isolated_node_and_self_loop():
    g = _graph([(0, 0)], n=2)
    assert sorted(maximal_paths(g)) == [[0], [1]]


def test_merge_cascade_is_capped():
    edges = []
    for k in range(20):  # 2**20 paths through a chain of diamonds
        a, b, c, d = 3 * k, 3 * k + 1, 3 * k + 2, 3 * k + 3
        edges += [(a, b), (a, c), (b, d), (c, d)]
    g = _graph(edges)
    assert len(maximal_paths(g, max_paths=50)) == 50


def test_points_and_missing_pos():
    g = _graph([(0, 1), (1, 2)])
    (points,) = graph_paths_points(g)
    assert points.shape == (3, 2) and points.dtype == np.float64
    del g.nodes[1]["pos"]
    with pytest.raises(ValueError, match="node 1 has no 'pos'"):
        maximal_paths(g)
