"""Aggregation of path proposals into one directed successor graph (the method's last step).

Proposals below ``p_min`` are dropped (with ``p_rel`` > 0, only those below both ``p_min`` and
``p_rel`` x the best proposal's score: a successor graph always has a path, so ``p_rel`` 1 keeps
at least the best one; 0 is the method's rule); the rest are merged one by one in order of decreasing
score. Each point of a path joins the nearest node of the graph built from the *earlier* paths if
it lies within ``d_max`` pixels (L2), otherwise it becomes a new node. Consecutive points of a path
are joined by an edge in the path's direction. No self-loops, no duplicate edges, and no edge whose
two nodes are already connected (either way) within a few edges: a path resampled with another
spacing than an earlier one would otherwise add shortcut edges, i.e. spurious splits. Node attributes: ``pos`` (float64 [x, y]) and
``score`` (the highest score of the paths through the node).

That rule (``rule="nearest"``, the method's) joins every point of a second path that lies within
``d_max`` of the first, so the split node lands where the two paths are ``d_max`` apart, downstream
of where they really part (the polyline-20 oracle of the 561 real graphs: SDA@20 0.377, SDA@50
0.822, APLS 0.899). ``rule="divergence"`` places the split where the paths diverge (the same
oracle: SDA@20 0.883, SDA@50 0.911, APLS 0.960; median split error 2.8 px):

* for a path, every point's distance to the graph built so far is measured to its *edges*
  (segments), not its nodes, so points on a shared stretch sampled with another spacing read ~0;
* the path *departs* where its final stretch farther than ``d_max`` begins (a predicted path that
  strays from a shared stretch and comes back has not left it); from there it walks back while the
  distance keeps falling (or rises by less than ``RAMP_EPS_PX``, the noise of resampled chords) and
  the point is not on the graph (``ON_GRAPH_PX``): that point is where the path leaves the graph, and its
  projection onto the nearest edge becomes the split node (an existing node when one is within
  ``SNAP_PX``, else a new node inserted into that edge);
* the points after it are added as new nodes in a chain from the split: a successor graph is a tree,
  so a path that has left the graph never rejoins it, and distinct leaves stay distinct;
* a path that never departs adds nothing (it is already in the graph); one that starts farther than
  ``d_max`` from the graph is merged by the ``nearest`` rule.
"""

from __future__ import annotations

from typing import Sequence

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from algt.config import DEFAULTS
from algt.graph import AGGREGATION_RULES

__all__ = ["AGGREGATION_RULES", "aggregate_paths"]

_POSTPROCESS = DEFAULTS["postprocess"]  # p_min, d_max (pixels; half of a typical 13 px node spacing plus margin)
SNAP_PX = 2.0  # divergence rule: a split this close to an existing node reuses it
ON_GRAPH_PX = 1.0  # divergence rule: a point this close to an edge is on the graph (the walk back stops)
RAMP_EPS_PX = 0.5  # divergence rule: the walk back goes on while the distance falls, or rises by less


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


def _distances_to_edges(points: np.ndarray, starts: np.ndarray, ends: np.ndarray):
    """Points (m, 2), segments ``starts``/``ends`` (E, 2) -> per point the distance to the nearest
    segment (m,), that segment's index (m,) and the parameter t in [0, 1] of the nearest point on it (m,)."""
    d = ends - starts  # (E, 2)
    length2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-12)
    t = np.clip(np.einsum("mej,ej->me", points[:, None, :] - starts[None], d) / length2, 0.0, 1.0)  # (m, E)
    nearest = starts[None] + t[..., None] * d[None]
    dist = np.linalg.norm(points[:, None, :] - nearest, axis=2)
    index = dist.argmin(axis=1)
    rows = np.arange(len(points))
    return dist[rows, index], index, t[rows, index]


def _add_chain(graph: nx.DiGraph, positions: list, points: np.ndarray, score: float, prev: int | None) -> None:
    for xy in points:
        node = len(positions)
        positions.append(xy.copy())
        graph.add_node(node, pos=xy.copy(), score=score)
        if prev is not None:
            graph.add_edge(prev, node)
        prev = node


def _merge_by_divergence(graph: nx.DiGraph, positions: list, points: np.ndarray, score: float, d_max: float) -> bool:
    """Add ``points`` by the divergence rule (module docstring); False if the path starts off the graph."""
    edges = list(graph.edges)
    if not edges:
        return False
    pos = np.array(positions)
    starts, ends = pos[[u for u, _ in edges]], pos[[v for _, v in edges]]
    dist, index, t = _distances_to_edges(points, starts, ends)
    if dist[0] > d_max:
        return False
    near = np.flatnonzero(dist <= d_max)
    last_on = int(near[-1])  # the path's final stretch off the graph starts after this point
    departs = last_on < len(points) - 1
    while 0 < last_on and dist[last_on] > ON_GRAPH_PX and dist[last_on - 1] < dist[last_on] + RAMP_EPS_PX:
        last_on -= 1
    u, v = edges[index[last_on]]
    for node in (u, v):
        graph.nodes[node]["score"] = max(graph.nodes[node]["score"], score)
    if not departs:
        return True
    foot = starts[index[last_on]] + t[last_on] * (ends[index[last_on]] - starts[index[last_on]])
    gaps = [np.linalg.norm(foot - pos[u]), np.linalg.norm(foot - pos[v])]
    if min(gaps) <= SNAP_PX:
        split = (u, v)[int(np.argmin(gaps))]
    else:
        split = len(positions)
        positions.append(foot.copy())
        graph.add_node(split, pos=foot.copy(), score=max(graph.nodes[u]["score"], score))
        graph.remove_edge(u, v)
        graph.add_edge(u, split)
        graph.add_edge(split, v)
    _add_chain(graph, positions, points[last_on + 1:], score, split)
    return True


def aggregate_paths(
    paths: Sequence[np.ndarray],
    scores: Sequence[float] | None = None,
    p_min: float = _POSTPROCESS["p_min"],
    d_max: float = _POSTPROCESS["d_max"],
    rule: str = _POSTPROCESS["aggregation"],
    p_rel: float = _POSTPROCESS["p_rel"],
) -> nx.DiGraph:
    """Merge paths (each (L_i, 2) pixels) with scores in [0, 1] into a DiGraph (rules above)."""
    if rule not in AGGREGATION_RULES:
        raise ValueError(f"unknown aggregation rule {rule!r}; choose one of {AGGREGATION_RULES}")
    if scores is None:
        scores = np.ones(len(paths))
    if len(scores) != len(paths):
        raise ValueError(f"got {len(paths)} paths but {len(scores)} scores")
    if not 0.0 <= p_rel <= 1.0:
        raise ValueError(f"p_rel must be in [0, 1] (a fraction of the best score), got {p_rel}")
    if p_rel > 0 and len(scores):
        p_min = min(p_min, p_rel * float(np.max(scores)))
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
        if rule == "divergence" and _merge_by_divergence(graph, positions, points, score, d_max):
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
