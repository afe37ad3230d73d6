"""Planning metrics against a plain re-statement of the reference's procedure.

The reference (``urbanlanegraph_evaluator``: ``GraphEvaluator.generate_paths``, ``evaluate_paths``,
``get_path_metrics`` and ``utils.find_closest_nodes``) is re-stated here from its description, on
networkx graphs with scipy's ``interp1d`` / ``cdist`` as it uses them; its two unseeded draws
(the start node, each successor) come from the same generator as algt's, in the same order, so
both must give the same walks and hence the same MMD / MED / SR. The one documented difference,
the stable sort of nearest nodes, does not matter here: the positions are jittered (no ties).
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
import pytest

from algt.metrics import graph_arrays
from algt.metrics.planning import planning_metrics, tile_rng

PENALTY = 5000.0


def _reference_planning(g_gt: nx.DiGraph, g_pred: nx.DiGraph, rng: np.random.Generator, num_paths: int = 100):
    from scipy.interpolate import interp1d
    from scipy.spatial.distance import cdist

    def closest(g, point, n=5):
        names = list(g.nodes())
        pos = np.array([g.nodes[k]["pos"] for k in names])
        order = np.argsort(cdist(pos, np.reshape(point, (1, 2)))[:, 0], kind="stable")[:n]
        return [names[i] for i in order]

    def plan(g, starts, ends):  # the first (start, end) candidate pair, in order, joined by a path
        pair = next(((s, e) for s in starts for e in ends if nx.has_path(g, s, e)), None)
        return None if pair is None else nx.shortest_path(g, *pair)

    paths = []  # (GT route, predicted route or None); None for a walk without a GT route
    for _ in range(num_paths):
        start = list(g_gt.nodes())[rng.integers(g_gt.number_of_nodes())]
        node = start
        for j in range(0, 100):
            successors = list(g_gt.successors(node))
            if not successors:
                break
            node = successors[rng.integers(0, len(successors))]
        if j < 50:
            continue
        p0, p1 = g_gt.nodes[start]["pos"], g_gt.nodes[node]["pos"]
        route_gt = plan(g_gt, closest(g_gt, p0), closest(g_gt, p1))
        if route_gt is None:
            paths.append(None)
            continue
        route_pred = plan(g_pred, closest(g_pred, p0), closest(g_pred, p1)) if g_pred.number_of_nodes() else None
        route_pred = route_pred if route_pred is not None and len(route_pred) >= 2 else None
        if len(route_gt) < 2 and route_pred is not None:
            return {"mmd": math.nan, "med": math.nan, "sr": math.nan}  # the reference's interp1d raises here
        paths.append((route_gt, route_pred))

    scores, successes = [], 0
    for pair in paths:
        if pair is None:
            continue
        route_gt, route_pred = pair
        if route_pred is None:
            scores.append((PENALTY, PENALTY))
            continue
        a = np.array([g_gt.nodes[n]["pos"] for n in route_gt])
        b = np.array([g_pred.nodes[n]["pos"] for n in route_pred])
        a = interp1d(np.arange(len(a)), a, axis=0)(np.linspace(0, len(a) - 1, 100))
        b = interp1d(np.arange(len(b)), b, axis=0)(np.linspace(0, len(b) - 1, 100))
        scores.append((np.mean(np.min(cdist(a, b), axis=1)), np.linalg.norm(a[-1] - b[-1])))
        successes += 1
    return {"mmd": float(np.mean([s[0] for s in scores])), "med": float(np.mean([s[1] for s in scores])),
            "sr": successes / len(paths)}


def _one_way_grid(n: int = 14, spacing: float = 40.0, seed: int = 0) -> nx.DiGraph:
    """Alternating one-way streets on an n x n grid (every node has one or two successors, walks of
    100 steps exist), positions jittered so that no two distances tie."""
    rng = np.random.default_rng(seed)
    g = nx.DiGraph()
    for r in range(n):
        for c in range(n):
            g.add_node(r * n + c, pos=np.array([c * spacing, r * spacing]) + rng.normal(0.0, 1.0, 2))
    for r in range(n):
        for c in range(n - 1):
            g.add_edge(r * n + c, r * n + c + 1) if r % 2 == 0 else g.add_edge(r * n + c + 1, r * n + c)
    for c in range(n):
        for r in range(n - 1):
            g.add_edge(r * n + c, (r + 1) * n + c) if c % 2 == 0 else g.add_edge((r + 1) * n + c, r * n + c)
    return _in_source_order(g)


def _in_source_order(g: nx.DiGraph) -> nx.DiGraph:
    """The same graph with its edges inserted by source node: networkx's shortest path searches
    from both ends, so among equally short routes the one found depends on the order of each
    node's predecessors too, which algt's arrays keep only in this form."""
    out = nx.DiGraph()
    out.add_nodes_from(g.nodes(data=True))
    out.add_edges_from(g.edges)
    return out


def _prediction(gt: nx.DiGraph, seed: int, drop_edges: float, drop_nodes: float) -> nx.DiGraph:
    """GT with jittered positions and some edges and nodes missing: some routes differ, some fail."""
    rng = np.random.default_rng(seed)
    pred = nx.DiGraph()
    kept = [n for n in gt.nodes if rng.random() >= drop_nodes]
    for n in kept:
        pred.add_node(n, pos=gt.nodes[n]["pos"] + rng.normal(0.0, 3.0, 2))
    pred.add_edges_from((u, v) for u, v in gt.edges if u in pred and v in pred and rng.random() >= drop_edges)
    return _in_source_order(nx.relabel_nodes(pred, {n: i for i, n in enumerate(pred.nodes)}))


# Where a walk returns near its start, its GT route can be a single node: the reference then scores
# a failed predicted route MMD = MED = 5000 px (seeds 2 and 5 hold such walks).


@pytest.mark.parametrize("seed, drop_edges, drop_nodes", [
    (1, 0.0, 0.0), (6, 0.1, 0.1), (7, 0.3, 0.05), (4, 0.5, 0.2),
    (2, 0.15, 0.0), (5, 0.15, 0.0)])
def test_planning_metrics_equal_the_re_stated_reference(seed, drop_edges, drop_nodes):
    gt = _one_way_grid(seed=seed)
    pred = _prediction(gt, seed, drop_edges, drop_nodes)
    ours = planning_metrics(graph_arrays(gt), graph_arrays(pred), tile_rng(seed, "tile"))
    reference = _reference_planning(gt, pred, tile_rng(seed, "tile"))
    assert ours == pytest.approx(reference, rel=1e-12, abs=1e-9)
    assert ours["mmd"] > 0.0 and (drop_edges == 0.0 or 0.0 < ours["sr"] < 1.0)  # failed routes in the means
