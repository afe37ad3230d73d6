"""Stitching the graphs of overlapping tiles into one graph without seams.

Each tile's graph (full-image px) covers its window; the stitch keeps of it the nodes its core
owns (:meth:`~algt.mapping.tiling.plan.TilePlan.owner`) and the edges between them. What is
cut is the edges that cross a core border: an *exit* ``u -> v`` of tile A (u owned by A, v by
another core) and an *entry* ``p -> w`` of tile B (w owned by B, p by another core) are the two
halves of one lane crossing the border, mapped twice in the overlap. Joins, in order:

1. every exit ``u -> v`` is joined to a node ``w`` owned by another tile within ``join_radius`` px
   of ``v``, heading like the edge (within ``max_angle``) and ahead of ``u``: an entry of that tile
   not yet joined first (the lane's first node on the other side), else the nearest such node.
   Where the neighbour has no such node (it did not map the lane there), tile A's own nodes past
   the border are kept (*filled*), one by one along its lane, until one of them meets a
   neighbour's node (joined there) or A's lane ends;
2. every entry ``p -> w`` left unjoined is joined from a node ``u`` of another tile near ``p``
   that has no outgoing edge yet (a lane end left dangling by step 1) with the same heading and
   ahead rules; where the other tile has no node there, B's nodes before the border are filled
   backwards the same way.

Each crossing is therefore linked once (no duplicate edge, no fork made by the stitch; a lane is
filled only where no other tile has a node within ``join_radius``) and a lane runs on across the
border (no gap) when either side mapped it there. Node ids follow the tile order and the
node order inside each tile, so the result does not depend on which process mapped which tile.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from algt.mapping.tiling.plan import TilePlan

__all__ = ["TileGraph", "stitch_tiles", "StitchStats", "JOIN_RADIUS", "JOIN_MAX_ANGLE"]

JOIN_RADIUS = 20.0  # px: 1.5 node spacings of the mapped lanes (13 px), less than a lane width apart (23 px)
JOIN_MAX_ANGLE = math.pi / 4


@dataclass
class TileGraph:
    """One tile's lane graph as arrays: ``pos`` ``(N, 2)`` float64 full-image px, ``edges``
    ``(E, 2)`` int64 indices into ``pos`` (directed ``u -> v``)."""

    pos: np.ndarray
    edges: np.ndarray

    @classmethod
    def from_networkx(cls, graph: nx.DiGraph, offset: tuple[float, float] = (0.0, 0.0)) -> "TileGraph":
        """From a graph with node ``pos`` (px), moved by ``offset`` (the window's corner)."""
        nodes = list(graph.nodes)
        index = {n: i for i, n in enumerate(nodes)}
        pos = np.array([graph.nodes[n]["pos"][:2] for n in nodes], dtype=np.float64).reshape(-1, 2)
        edges = np.array([(index[u], index[v]) for u, v in graph.edges], dtype=np.int64).reshape(-1, 2)
        return cls(pos + np.asarray(offset, dtype=np.float64), edges)

    def directions(self) -> np.ndarray:
        """``(N, 2)`` unit direction of each node: to its first successor, else from its first
        predecessor (zero for an isolated node)."""
        d = np.zeros_like(self.pos)
        have = np.zeros(len(self.pos), dtype=bool)
        for u, v in self.edges[::-1]:  # the first edge of a node is written last
            d[u], have[u] = self.pos[v] - self.pos[u], True
        for u, v in self.edges[::-1]:
            if not have[v]:
                d[v] = self.pos[v] - self.pos[u]
        norm = np.linalg.norm(d, axis=1, keepdims=True)
        return np.divide(d, norm, out=np.zeros_like(d), where=norm > 0)


@dataclass
class StitchStats:
    """What the stitch did: border ``exits`` (edges leaving a core), how many were ``joined`` at
    once, how many entries were joined in the second pass (``joined_entries``), ``unmatched``
    exits (a lane the neighbour did not map there) and the nodes ``filled`` in for them."""

    exits: int = 0
    joined: int = 0
    joined_entries: int = 0
    unmatched: int = 0
    filled: int = 0


def _adjacency(edges: np.ndarray, n: int, side: int) -> list[list[int]]:
    """Successors (``side`` 0) or predecessors (1) of each of ``n`` nodes."""
    out: list[list[int]] = [[] for _ in range(n)]
    for e in edges:
        out[int(e[side])].append(int(e[1 - side]))
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    n = float(np.hypot(*v))
    return v / n if n > 0 else v


def stitch_tiles(plan: TilePlan, tiles: list[TileGraph], join_radius: float = JOIN_RADIUS,
                 max_angle: float = JOIN_MAX_ANGLE) -> tuple[nx.DiGraph, StitchStats]:
    """One graph (node ``pos``, full-image px) from ``tiles[i]``, the graph of ``plan.tiles[i]``."""
    if len(tiles) != len(plan.tiles):
        raise ValueError(f"{len(tiles)} tile graphs for a plan of {len(plan.tiles)} tiles")
    cos_max = math.cos(max_angle)
    pos, tile_of, direction, local_ids = [], [], [], []
    internal, exits, entries = [], [], []  # exits (u global, tile, v local); entries (w global, tile, p local)
    start = 0
    for t, graph in enumerate(tiles):
        kept = plan.owner(graph.pos) == t if len(graph.pos) else np.zeros(0, dtype=bool)
        ids = np.full(len(graph.pos), -1, dtype=np.int64)
        ids[kept] = start + np.arange(int(kept.sum()))
        start += int(kept.sum())
        local_ids.append(ids)
        pos.append(graph.pos[kept])
        direction.append(graph.directions()[kept])
        tile_of.append(np.full(int(kept.sum()), t, dtype=np.int64))
        for u, v in graph.edges:
            if kept[u] and kept[v]:
                internal.append((ids[u], ids[v]))
            elif kept[u]:
                exits.append((ids[u], t, int(v)))
            elif kept[v]:
                entries.append((ids[v], t, int(u)))
    pos, tile_of, direction = np.concatenate(pos), np.concatenate(tile_of), np.concatenate(direction)
    stats = StitchStats(exits=len(exits))
    edges = set(map(tuple, internal))
    out_degree = np.zeros(len(pos), dtype=np.int64)
    for u, _ in edges:
        out_degree[u] += 1
    entry_ids = {w for w, _, _ in entries}
    joined_into: set[int] = set()
    tree = cKDTree(pos) if len(pos) else None
    filled_pos: list[np.ndarray] = []  # nodes a tile adds in a neighbour's core where that one mapped nothing
    succ = [_adjacency(g.edges, len(g.pos), 0) for g in tiles]
    pred = [_adjacency(g.edges, len(g.pos), 1) for g in tiles]

    def candidates(near: np.ndarray, d: np.ndarray, other_than: int, ref: np.ndarray, side: int) -> list[int]:
        """Nodes of tiles other than ``other_than`` within the radius of ``near``, nearest first,
        heading like ``d`` and ahead of ``ref`` (``side`` +1) or behind it (-1)."""
        if tree is None:
            return []
        found = tree.query_ball_point(near, join_radius)
        return [int(w) for w in sorted(found, key=lambda w: (float(np.hypot(*(pos[w] - near))), w))
                if tile_of[w] != other_than and float(direction[w] @ d) >= cos_max
                and side * float((pos[w] - ref) @ d) > 0]

    filler_of: dict[tuple[int, int], int] = {}  # (tile, local node) -> its filler

    def add_filler(t: int, x: int) -> int:
        filled_pos.append(tiles[t].pos[x])
        filler_of[t, x] = len(pos) + len(filled_pos) - 1
        return filler_of[t, x]

    def where(n: int) -> np.ndarray:
        return pos[n] if n < len(pos) else filled_pos[n - len(pos)]

    for u, t, v in exits:
        g, prev, x = tiles[t], u, v
        while True:  # along tile t's lane past its core border, until a node of the neighbour is met
            d = _unit(g.pos[x] - where(prev))
            found = candidates(g.pos[x], d, t, where(prev), +1)
            fresh = [w for w in found if w in entry_ids and w not in joined_into]
            w = (fresh or found or [None])[0]
            if w is not None:
                edges.add((prev, w))
                joined_into.add(w)
                stats.joined += int(prev == u)
                break
            if prev == u:
                stats.unmatched += 1
            if (t, x) in filler_of:  # another lane of t filled this one already (lanes merging)
                edges.add((prev, filler_of[t, x]))
                break
            node = add_filler(t, x)
            edges.add((prev, node))
            nxt = succ[t][x]
            if len(nxt) != 1 or local_ids[t][nxt[0]] >= 0:  # a branch, the end, or back in t's core
                if len(nxt) == 1:
                    edges.add((node, int(local_ids[t][nxt[0]])))
                break
            prev, x = node, nxt[0]
    out_degree = np.zeros(len(pos) + len(filled_pos), dtype=np.int64)
    for a, _ in edges:
        out_degree[a] += 1
    for w, t, p in entries:
        if w in joined_into:
            continue
        g, nxt, x = tiles[t], w, p
        while True:  # back along tile t's lane past its core border, until a lane end of the neighbour
            d = _unit(where(nxt) - g.pos[x])
            found = candidates(g.pos[x], d, t, where(nxt), -1)
            if found:
                dangling = [a for a in found if a < len(out_degree) and out_degree[a] == 0]
                if dangling:
                    edges.add((dangling[0], nxt))
                    out_degree[dangling[0]] += 1
                    stats.joined_entries += int(nxt == w)
                break  # the neighbour mapped this lane here: nothing to fill
            if (t, x) in filler_of:  # lanes splitting: filled from another entry already
                edges.add((filler_of[t, x], nxt))
                break
            node = add_filler(t, x)
            edges.add((node, nxt))
            out_degree = np.append(out_degree, 1)
            back = pred[t][x]
            if len(back) != 1 or local_ids[t][back[0]] >= 0:
                if len(back) == 1:
                    edges.add((int(local_ids[t][back[0]]), node))
                break
            nxt, x = node, back[0]
    if filled_pos:
        pos = np.concatenate([pos, np.array(filled_pos).reshape(-1, 2)])
    stats.filled = len(filled_pos)
    graph = nx.DiGraph()
    for i, p in enumerate(pos):
        graph.add_node(i, pos=p.copy())
    graph.add_edges_from(sorted(edges))
    return graph, stats
