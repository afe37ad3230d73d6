"""Decomposition of a successor lane graph into its maximal paths.

A maximal path runs from a root (in-degree 0) to a leaf (out-degree 0). Real ground truth is a
forest of trees, but predicted graphs may hold merges and cycles, so the rule is:

* Roots are the nodes of in-degree 0, in node order. A weakly connected part of the graph that no
  root reaches (for instance a pure cycle) gets one extra root: its node nearest the ego start
  ``(128, 255)``.
* From each root a depth-first search enumerates simple paths (no node twice). A path ends at a
  leaf, or where every successor is already on the path (the cycle is cut there).
* Merges (in-degree >= 2) are traversed from each side, so paths may share suffixes. The number of
  paths is capped by ``max_paths`` (merge cascades can otherwise grow exponentially).
"""

from __future__ import annotations

from typing import Hashable

import networkx as nx
import numpy as np

from algt.graph import EGO_ROI_XY
from algt.graph.io import node_positions

__all__ = ["maximal_paths", "path_points", "graph_paths_points", "split_nodes"]


def _roots(graph: nx.DiGraph, pos: dict) -> list[Hashable]:
    roots = [n for n in graph.nodes if graph.in_degree(n) == 0]
    reached = set()
    for r in roots:
        reached.add(r)
        reached.update(nx.descendants(graph, r))
    ego = np.asarray(EGO_ROI_XY)
    while len(reached) < graph.number_of_nodes():
        rest = [n for n in graph.nodes if n not in reached]
        root = min(rest, key=lambda n: float(np.sum((pos[n] - ego) ** 2)))
        roots.append(root)
        reached.add(root)
        reached.update(nx.descendants(graph, root))
    return roots


def maximal_paths(graph: nx.DiGraph, max_paths: int = 1000) -> list[list[Hashable]]:
    """All maximal paths of ``graph`` as lists of node ids (rule in the module docstring).

    An isolated node is a path of length one. Self-loops are ignored.
    """
    pos = node_positions(graph)
    paths: list[list[Hashable]] = []
    for root in _roots(graph, pos):
        stack = [(root, [root], {root})]
        while stack and len(paths) < max_paths:
            node, path, on_path = stack.pop()
            nexts = [s for s in graph.successors(node) if s not in on_path]
            if not nexts:
                paths.append(path)
                continue
            for succ in reversed(nexts):  # reversed: the first successor is explored first
                stack.append((succ, path + [succ], on_path | {succ}))
    return paths


def path_points(graph: nx.Graph, path: list[Hashable]) -> np.ndarray:
    """Node positions along ``path``: float64 array (L, 2) of [x, y] pixels."""
    return np.array([np.asarray(graph.nodes[n]["pos"], dtype=np.float64)[:2] for n in path]).reshape(-1, 2)


def graph_paths_points(graph: nx.DiGraph, max_paths: int = 1000) -> list[np.ndarray]:
    """The maximal paths of ``graph`` as point arrays (L_i, 2) in pixels."""
    return [path_points(graph, p) for p in maximal_paths(graph, max_paths=max_paths)]


def split_nodes(graph: nx.DiGraph) -> list[Hashable]:
    """Nodes with out-degree >= 2 (the benchmark's definition of a split; self-loops count)."""
    return [n for n in graph.nodes if graph.out_degree(n) >= 2]
