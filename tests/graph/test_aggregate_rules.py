"""The merge rules of :func:`algt.graph.aggregate.aggregate_paths`, one rule per test, at their boundaries.

``nearest`` (the method's): a point joins the nearest node of the graph built from the *earlier*
(higher-score) paths when it lies within ``d_max`` px (inclusive), else it becomes a new node;
consecutive points are joined by an edge unless that edge would be a self-loop, a duplicate, or a
shortcut between nodes already connected (either way) within a few edges. ``divergence``: the split
sits where the path leaves the graph; a path that strays and comes back has not left it; a split
within ``SNAP_PX`` of a node reuses it.
"""

import networkx as nx
import numpy as np
import pytest

from algt.graph.aggregate import SNAP_PX, aggregate_paths


def _column(x: float, ys) -> np.ndarray:
    ys = np.asarray(ys, dtype=np.float64)
    return np.stack([np.full(len(ys), x), ys], axis=1)


TRUNK = _column(128.0, np.arange(250.0, 0.0, -20.0))  # 13 points, 20 px apart, upwards


def _positions(g):
    return {n: tuple(g.nodes[n]["pos"]) for n in g}


@pytest.mark.parametrize("offset, joins", [(8.0, True), (8.0 + 1e-6, False)])
def test_d_max_is_inclusive(offset, joins):
    """A point exactly d_max px from a node joins it; a hair farther it is a node of its own."""
    g = aggregate_paths([TRUNK, TRUNK + [offset, 0.0]], scores=[0.9, 0.8], d_max=8.0)
    if joins:
        assert g.number_of_nodes() == len(TRUNK)
        assert sorted(g.edges) == [(i, i + 1) for i in range(len(TRUNK) - 1)]
    else:
        assert g.number_of_nodes() == 2 * len(TRUNK)
        assert nx.number_weakly_connected_components(g) == 2


def test_points_of_one_path_never_merge_with_each_other():
    """Merging is into the earlier paths only: a dense path keeps every one of its points."""
    dense = _column(128.0, np.arange(255.0, 200.0, -3.0))  # 3 px apart, d_max 8
    g = aggregate_paths([dense], d_max=8.0)
    assert g.number_of_nodes() == len(dense)
    assert [tuple(g.nodes[n]["pos"]) for n in nx.topological_sort(g)] == [tuple(p) for p in dense]


def test_the_higher_score_path_is_the_earlier_one_whatever_the_input_order():
    """Paths merge in order of decreasing score: the shared nodes keep the best path's positions
    and score, and the lower-score path's own points only add its new stretch."""
    low = np.concatenate([TRUNK + [3.0, 0.0], _column(131.0, [-20.0, -40.0])])
    g = aggregate_paths([low, TRUNK], scores=[0.6, 0.9], d_max=8.0)
    assert g.number_of_nodes() == len(TRUNK) + 2
    trunk_nodes = [n for n in g if g.nodes[n]["pos"][0] == 128.0]
    assert sorted(_positions(g)[n] for n in trunk_nodes) == sorted(tuple(p) for p in TRUNK)
    assert all(g.nodes[n]["score"] == 0.9 for n in trunk_nodes)
    assert sorted(g.nodes[n]["score"] for n in g if n not in trunk_nodes) == [0.6, 0.6]
    # the new stretch hangs off the trunk's last node
    top = min(trunk_nodes, key=lambda n: g.nodes[n]["pos"][1])
    assert g.out_degree(top) == 1 and g.nodes[next(iter(g.successors(top)))]["pos"][0] == 131.0


def test_a_resampled_path_adds_no_shortcut_edges():
    """A path along the trunk with every third point joins nodes 3 edges apart: no edge is added."""
    sparse = TRUNK[::3] + [1.0, 0.0]
    g = aggregate_paths([TRUNK, sparse], scores=[0.9, 0.8], d_max=8.0)
    assert sorted(g.edges) == [(i, i + 1) for i in range(len(TRUNK) - 1)]


def test_a_path_against_the_graph_adds_no_backward_edges():
    """Nodes connected the other way round are connected: no 2-cycles, the graph stays acyclic."""
    backwards = TRUNK[::-1] + [2.0, 0.0]
    g = aggregate_paths([TRUNK, backwards], scores=[0.9, 0.8], d_max=8.0)
    assert sorted(g.edges) == [(i, i + 1) for i in range(len(TRUNK) - 1)]
    assert nx.is_directed_acyclic_graph(g)


def test_consecutive_points_on_one_node_make_no_self_loop():
    stutter = np.repeat(TRUNK, 2, axis=0) + [1.0, 0.0]  # every point twice
    g = aggregate_paths([TRUNK, stutter], scores=[0.9, 0.8], d_max=8.0)
    assert nx.number_of_selfloops(g) == 0 and g.number_of_edges() == len(TRUNK) - 1


def test_p_min_is_inclusive_and_non_finite_paths_are_dropped():
    other = TRUNK + [100.0, 0.0]
    broken = TRUNK + [-100.0, 0.0]
    broken[3] = np.nan
    g = aggregate_paths([TRUNK, other, broken], scores=[0.5, 0.5 - 1e-9, 0.9], p_min=0.5)
    assert sorted(_positions(g).values()) == sorted(tuple(p) for p in TRUNK)


def test_divergence_a_path_that_strays_and_comes_back_adds_nothing():
    """Only the path's *final* stretch off the graph counts: a detour that returns has not left it."""
    detour = TRUNK.copy()
    detour[4:7, 0] += 20.0  # 20 px off for three points, then back on the trunk to its end
    g = aggregate_paths([TRUNK, detour], scores=[0.9, 0.8], d_max=8.0, rule="divergence")
    assert g.number_of_nodes() == len(TRUNK) and g.number_of_edges() == len(TRUNK) - 1
    # the nearest rule instead adds the detour's three points as a branch and back
    nearest = aggregate_paths([TRUNK, detour], scores=[0.9, 0.8], d_max=8.0)
    assert nearest.number_of_nodes() == len(TRUNK) + 3


@pytest.mark.parametrize("shift, inserted", [(SNAP_PX - 0.5, False), (SNAP_PX + 1.0, True)])
def test_divergence_a_split_next_to_a_node_reuses_it(shift, inserted):
    """The branch parts from the trunk ``shift`` px above trunk node 6: within SNAP_PX the split is
    that node, farther a new node inserted into the trunk's edge."""
    split = TRUNK[6] - [0.0, shift]
    shared = _column(128.0, np.linspace(250.0, split[1], 5))
    branch = np.linspace(split, split + [-60.0, -60.0], 6)[1:]
    left = np.concatenate([shared, branch])
    g = aggregate_paths([TRUNK, left], scores=[0.9, 0.8], d_max=8.0, rule="divergence")
    (fork,) = [n for n in g if g.out_degree(n) == 2]
    assert g.number_of_nodes() == len(TRUNK) + len(branch) + int(inserted)
    expected = split if inserted else TRUNK[6]
    np.testing.assert_allclose(g.nodes[fork]["pos"], expected, atol=1e-9)
    assert nx.is_arborescence(g)
