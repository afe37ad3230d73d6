import networkx as nx
import numpy as np
import pytest
from shapely.geometry import LineString, Point
from shapely.ops import unary_union

from algt.graph.aggregate import aggregate_paths
from algt.graph.paths import graph_paths_points
from algt.graph.representation import Representation
from algt.pipeline import oracle_graph


def _positions_edges(g):
    key = {n: tuple(np.round(g.nodes[n]["pos"], 9)) for n in g}
    return set(key.values()), {(key[u], key[v]) for u, v in g.edges}


def test_aggregating_the_real_paths_reproduces_each_graph(real_graphs):
    for g in real_graphs:
        rebuilt = aggregate_paths(graph_paths_points(g), d_max=0.5)
        assert rebuilt.number_of_nodes() == g.number_of_nodes()
        assert _positions_edges(rebuilt) == _positions_edges(g)


@pytest.mark.parametrize("representation,n,limit", [("polyline", 20, 1e-6), ("bezier", 10, 3.0)])
def test_oracle_nodes_stay_on_the_real_curves(real_graphs, representation, n, limit):
    distances = []
    for g in real_graphs:
        union = unary_union([LineString(p) if len(p) > 1 else Point(p[0]) for p in graph_paths_points(g)])
        pred = oracle_graph(g, Representation(representation, n), d_max=8.0)
        distances += [union.distance(Point(p)) for _, p in pred.nodes(data="pos")]
    # measured: polyline-20 max 2e-14 px; Bezier-10 p99 0.7 px, max 2.5 px
    assert max(distances) < limit
    assert np.percentile(distances, 99) < limit / 3 + 1e-9


def test_merge_rules():
    trunk = np.stack([np.full(10, 128.0), np.linspace(255, 138, 10)], axis=1)
    left = np.concatenate([trunk, trunk[-1] + np.array([[-13.0 * k, -13.0 * k] for k in range(1, 5)])])
    right = np.concatenate([trunk + [0.3, 0.0], trunk[-1] + np.array([[13.0 * k, -13.0 * k] for k in range(1, 5)])])
    g = aggregate_paths([left, right, left + 100], scores=[0.9, 0.8, 0.1], p_min=0.5, d_max=4.0)
    assert g.number_of_nodes() == 10 + 4 + 4  # the low-score path is dropped, the trunk shared
    assert [n for n in g if g.out_degree(n) >= 2] == [9]
    assert nx.is_directed_acyclic_graph(g)
    assert not any(u == v for u, v in g.edges)
    assert all(g.nodes[n]["score"] == 0.9 for n in range(10))
    assert g.nodes[17]["score"] == 0.8


def test_relative_threshold_keeps_the_best_paths_of_an_unsure_image():
    """p_rel: a path is kept when its score reaches p_min or p_rel x the image's best score."""
    trunk = np.stack([np.full(10, 128.0), np.linspace(255, 138, 10)], axis=1)
    far = trunk + [60.0, 0.0]
    paths, scores = [trunk, far], [0.3, 0.2]
    assert aggregate_paths(paths, scores, p_min=0.5).number_of_nodes() == 0  # the method's rule
    best = aggregate_paths(paths, scores, p_min=0.5, p_rel=1.0)
    assert best.number_of_nodes() == 10 and {g["score"] for _, g in best.nodes(data=True)} == {0.3}
    assert aggregate_paths(paths, scores, p_min=0.5, p_rel=0.6).number_of_nodes() == 20  # 0.2 >= 0.6 x 0.3
    assert aggregate_paths(paths, scores, p_min=0.5, p_rel=0.7).number_of_nodes() == 10
    assert aggregate_paths(paths, [0.9, 0.6], p_min=0.5, p_rel=0.9).number_of_nodes() == 20  # p_min still keeps 0.6
    with pytest.raises(ValueError, match="p_rel"):
        aggregate_paths(paths, scores, p_rel=1.5)


def test_resampled_paths_do_not_create_shortcut_splits():
    line = np.stack([np.full(30, 128.0), np.linspace(255, 0, 30)], axis=1)
    g = aggregate_paths([line[::2], line[::3]], d_max=10.0)  # spacing 17.6 and 26.4 px
    assert all(g.out_degree(n) <= 1 for n in g)
    assert nx.is_directed_acyclic_graph(g)


def test_score_mismatch_and_empty():
    with pytest.raises(ValueError):
        aggregate_paths([np.zeros((3, 2))], scores=[0.5, 0.6])
    assert aggregate_paths([]).number_of_nodes() == 0


def _fork(split_y: float):
    """Two paths up from the ego that part at (128, split_y): one straight (17 px spacing, no point at
    the split), one bearing slightly left (its own spacing on the shared stretch)."""
    straight = np.stack([np.full(16, 128.0), np.linspace(255, 0, 16)], axis=1)
    shared = np.stack([np.full(7, 128.0), np.linspace(255, split_y, 7)], axis=1)
    left = np.concatenate([shared, np.linspace([128.0, split_y], [90.0, split_y - 110], 9)[1:]])
    return straight, left


@pytest.mark.parametrize("split_y", [150.0, 120.0])
def test_divergence_rule_puts_the_split_where_the_paths_part(split_y):
    straight, left = _fork(split_y)
    g = aggregate_paths([straight, left], d_max=8.0, rule="divergence")
    splits = [n for n in g if g.out_degree(n) >= 2]
    assert len(splits) == 1
    assert np.linalg.norm(g.nodes[splits[0]]["pos"] - [128.0, split_y]) < 3.0
    # the method's rule joins the branch until it is d_max away: its split lands downstream
    nearest = aggregate_paths([straight, left], d_max=8.0)
    (s,) = [n for n in nearest if nearest.out_degree(n) >= 2]
    assert np.linalg.norm(nearest.nodes[s]["pos"] - [128.0, split_y]) > 6.0
    assert nx.is_directed_acyclic_graph(g) and all(g.in_degree(n) <= 1 for n in g)
    assert sum(1 for n in g if g.out_degree(n) == 0) == 2


def test_divergence_rule_inserts_the_split_into_an_edge_and_keeps_the_trunk():
    straight, left = _fork(150.0)
    g = aggregate_paths([straight, left], d_max=8.0, rule="divergence")
    trunk_nodes = [n for n in g if abs(g.nodes[n]["pos"][0] - 128.0) < 1e-9]
    # the straight path's nodes and edges stay a chain from the ego to the top (the split sits on it)
    assert nx.has_path(g, 0, max(trunk_nodes, key=lambda n: -g.nodes[n]["pos"][1]))
    assert g.number_of_nodes() == len(straight) + 1 + 8  # the split inserted, the branch's own points


def test_divergence_rule_covered_paths_add_nothing_and_far_starts_fall_back():
    straight, left = _fork(150.0)
    g = aggregate_paths([straight, straight + [2.0, 0.0], straight[:8]], d_max=8.0, rule="divergence")
    assert g.number_of_nodes() == len(straight)
    far = aggregate_paths([straight, straight + [100.0, 0.0]], d_max=8.0, rule="divergence")
    assert far.number_of_nodes() == 2 * len(straight)  # starts off the graph: the nearest rule, nothing joins
    with pytest.raises(ValueError, match="aggregation rule"):
        aggregate_paths([straight], rule="closest")


def test_divergence_rule_oracle_on_the_real_graphs_finds_the_splits(real_graphs):
    from scipy.optimize import linear_sum_assignment

    errors = {"nearest": [], "divergence": []}
    for g in real_graphs[:150]:
        gt = np.array([g.nodes[n]["pos"] for n in g if g.out_degree(n) >= 2]).reshape(-1, 2)
        for rule, out in errors.items():
            pred = oracle_graph(g, Representation("polyline", 20), 8.0, aggregation=rule)
            found = np.array([pred.nodes[n]["pos"] for n in pred if pred.out_degree(n) >= 2]).reshape(-1, 2)
            if len(gt) and len(found):
                cost = np.linalg.norm(gt[:, None] - found[None], axis=2)
                out += list(cost[linear_sum_assignment(cost)])
    # measured on all 561: median split error 21.8 px (nearest) vs 2.8 px (divergence)
    assert np.median(errors["divergence"]) < 5.0 < 15.0 < np.median(errors["nearest"])
