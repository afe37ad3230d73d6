"""Aggregation of path proposals into one directed successor graph (the method's last step).

Proposals below ``p_min`` are dropped; the rest are merged one by one in order of decreasing
score. Each point of a path joins the nearest node of the graph built from the *earlier* paths if
it lies within ``d_max`` pixels (L2), otherwise it becomes a new node. Consecutive points of a path
are joined by an edge in the path's direction. No self-loops, no duplicate edges, and no edge whose
two nodes are already connected (either way) within a few edges: a path resampled with another
spacing than an earlier one would otherwise add shortcut edges, i.e. spurious splits. Node attributes: ``pos`` (float64 [x, y]) and
``score`` (the highest score of the paths through the node).
"""

from __future__ import annotations

from typing import Sequence

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

__all__ = ["DEFAULT_P_MIN", "DEFAULT_D_MAX", "aggregate_paths"]

DEFAULT_P_MIN = 0.5
DEFAULT_D_MAX = 8.0  # pixels (1.2 m); half of a typical 13 px node spacing plus margin


def _reaches(graph: nx.DiGraph, source: int, target: int, max_hops: int) -> bool:
    frontier = {source}
    for _ in range(max_hops):
        frontier = {s for n in frontier for s in graph.successors(n)}
        if target in frontier:
            return True
        if not frontier:
            return False
    return False


def _connected(graph: nx.DiGraph, a: int, b: int, max_hops: int = 4) -> bool:
    return _reaches(graph, a, b, max_hops) or _reaches(graph, b, a, max_hops)


def aggregate_paths(
    paths: Sequence[np.ndarray],
    scores: Sequence[float] | None = None,
    p_min: float = DEFAULT_P_MIN,
    d_max: float = DEFAULT_D_MAX,
) -> nx.DiGraph:
    """Merge paths (each (L_i, 2) pixels) with scores in [0, 1] into a DiGraph (rule above)."""
    if scores is None:
        scores = np.ones(len(paths))
    if len(scores) != len(paths):
        raise ValueError(f"got {len(paths)} paths but {len(scores)} scores")
    order = sorted(range(len(paths)), key=lambda i: -float(scores[i]))
    graph = nx.DiGraph()
    positions: list[np.ndarray] = []
    for i in order:
        score = float(scores[i])
        if score < p_min:
            continue
        points = np.asarray(paths[i], dtype=np.float64).reshape(-1, 2)
        if not np.all(np.isfinite(points)):
            continue
        tree = cKDTree(np.array(positions)) if positions else None
        prev = None
        for xy in points:
            node = None
            if tree is not None:
                dist, idx = tree.query(xy)
                if dist <= d_max:
                    node = int(idx)
            if node is None:
                node = len(positions)
                positions.append(xy.copy())
                graph.add_node(node, pos=xy.copy(), score=score)
            else:
                graph.nodes[node]["score"] = max(graph.nodes[node]["score"], score)
            if prev is not None and prev != node and not _connected(graph, prev, node):
                graph.add_edge(prev, node)
            prev = node
    return graph
