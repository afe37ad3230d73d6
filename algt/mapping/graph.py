"""The global lane graph that ``algt map`` grows: fused nodes, directed edges, leaves."""

from __future__ import annotations

import math

import networkx as nx
import numpy as np

__all__ = ["GlobalGraph"]


class GlobalGraph:
    """A directed lane graph in image pixels into which successor graphs are merged.

    A merged node within ``merge_radius`` px of an existing node (not already used by the same
    merge, and with a lane direction within ``max_angle`` radians of the existing node's, so that
    lanes crossing in a junction stay apart) is fused with it: the position becomes the running mean of all positions fused
    there. Edges keep their direction; self-loops from fusing are dropped. A uniform grid of
    ``merge_radius`` cells finds the neighbours.
    """

    def __init__(self, merge_radius: float = 6.0, max_angle: float = 0.8):
        if merge_radius <= 0:
            raise ValueError(f"merge radius must be > 0 px, got {merge_radius}")
        self.merge_radius = float(merge_radius)
        self.max_angle = float(max_angle)
        self.sum_xy: list[list[float]] = []  # per node: summed x, y
        self.count: list[int] = []
        self.edges: set[tuple[int, int]] = set()
        self.succ: dict[int, set[int]] = {}
        self.pred: dict[int, set[int]] = {}
        self._grid: dict[tuple[int, int], list[int]] = {}

    # ------------------------------------------------------------------ state
    @property
    def num_nodes(self) -> int:
        return len(self.count)

    def position(self, node: int) -> tuple[float, float]:
        s, c = self.sum_xy[node], self.count[node]
        return s[0] / c, s[1] / c

    def positions(self) -> np.ndarray:
        """``(N, 2)`` float64 node positions (pixels)."""
        if not self.count:
            return np.zeros((0, 2))
        return np.asarray(self.sum_xy, dtype=np.float64) / np.asarray(self.count, dtype=np.float64)[:, None]

    def state(self) -> dict:
        """Plain data for a resumable checkpoint."""
        return {"merge_radius": self.merge_radius, "max_angle": self.max_angle, "sum_xy": self.sum_xy, "count": self.count,
                "edges": sorted(self.edges)}

    @classmethod
    def from_state(cls, state: dict) -> "GlobalGraph":
        g = cls(state["merge_radius"], state["max_angle"])
        for s, c in zip(state["sum_xy"], state["count"]):
            node = g._new_node(float(s[0]) / c, float(s[1]) / c, int(c))
            g.sum_xy[node] = [float(s[0]), float(s[1])]  # the exact sums, not mean x count
        for u, v in state["edges"]:
            g._add_edge(int(u), int(v))
        return g

    def _add_edge(self, a: int, b: int) -> None:
        self.edges.add((a, b))
        self.succ.setdefault(a, set()).add(b)
        self.pred.setdefault(b, set()).add(a)

    # ------------------------------------------------------------------ building
    def _cell(self, x: float, y: float) -> tuple[int, int]:
        return int(math.floor(x / self.merge_radius)), int(math.floor(y / self.merge_radius))

    def _new_node(self, x: float, y: float, count: int = 1) -> int:
        node = len(self.count)
        self.sum_xy.append([x * count, y * count])
        self.count.append(count)
        self._grid.setdefault(self._cell(x, y), []).append(node)
        return node

    def _headings(self, node: int) -> list[float]:
        """Lane directions at a node: to each successor and from each predecessor (radians)."""
        x, y = self.position(node)
        out = []
        for v in self.succ.get(node, ()):
            qx, qy = self.position(v)
            out.append(math.atan2(qy - y, qx - x))
        for u in self.pred.get(node, ()):
            px, py = self.position(u)
            out.append(math.atan2(y - py, x - px))
        return out

    def _nearest(self, x: float, y: float, exclude: set[int], headings: list[float] = ()) -> int | None:
        cx, cy = self._cell(x, y)
        best, best_d = None, self.merge_radius
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for node in self._grid.get((cx + dx, cy + dy), ()):
                    if node in exclude:
                        continue
                    if headings:
                        other = self._headings(node)
                        if other and not any(_angle(a, b) <= self.max_angle for a in headings for b in other):
                            continue  # another lane crossing here: not the same lane
                    px, py = self.position(node)
                    d = math.hypot(px - x, py - y)
                    if d <= best_d:
                        best, best_d = node, d
        return best

    def _fuse(self, node: int, x: float, y: float) -> None:
        old = self._cell(*self.position(node))
        self.sum_xy[node][0] += x
        self.sum_xy[node][1] += y
        self.count[node] += 1
        new = self._cell(*self.position(node))
        if new != old:
            self._grid[old].remove(node)
            self._grid.setdefault(new, []).append(node)

    def merge(self, graph: nx.DiGraph) -> dict:
        """Merge a directed graph (node ``pos`` in image px); returns its node -> global node."""
        mapping: dict = {}
        used: set[int] = set()
        for n, pos in graph.nodes(data="pos"):
            x, y = float(pos[0]), float(pos[1])
            near = self._nearest(x, y, used, _headings_in(graph, n))
            if near is None:
                near = self._new_node(x, y)
            else:
                self._fuse(near, x, y)
            used.add(near)
            mapping[n] = near
        for u, v in graph.edges():
            a, b = mapping[u], mapping[v]
            if a != b:
                self._add_edge(a, b)
        return mapping

    def covered(self, x: float, y: float, heading: float, radius: float, max_angle: float) -> bool:
        """Whether a node within ``radius`` px, not behind the pose (its offset along ``heading``
        >= 0), has an outgoing edge within ``max_angle`` of ``heading`` (the lane ahead is mapped
        already). Nodes behind do not count: the lane a leaf ends is mapped up to the leaf only."""
        cx, cy = self._cell(x, y)
        reach = int(math.ceil(radius / self.merge_radius))
        for dx in range(-reach, reach + 1):
            for dy in range(-reach, reach + 1):
                for node in self._grid.get((cx + dx, cy + dy), ()):
                    px, py = self.position(node)
                    if math.hypot(px - x, py - y) > radius or \
                            (px - x) * math.cos(heading) + (py - y) * math.sin(heading) < 0:
                        continue
                    for v in self.succ.get(node, ()):
                        qx, qy = self.position(v)
                        a = math.atan2(qy - py, qx - px) - heading
                        if abs((a + math.pi) % (2 * math.pi) - math.pi) < max_angle:
                            return True
        return False

    # ------------------------------------------------------------------ output
    def to_networkx(self, offset: tuple[float, float] = (0.0, 0.0), scale: float = 1.0) -> nx.DiGraph:
        """DiGraph with ``pos = position * scale + offset`` (float64 [x, y]), nodes 0..N-1, the
        edges in sorted order; nodes without edges are left out."""
        xy = self.positions() * scale + np.asarray(offset, dtype=np.float64)
        used = sorted({n for e in self.edges for n in e})
        index = {n: i for i, n in enumerate(used)}
        out = nx.DiGraph()
        for n in used:
            out.add_node(index[n], pos=xy[n].copy())
        out.add_edges_from((index[u], index[v]) for u, v in sorted(self.edges))
        return out

    def leaves(self) -> list[int]:
        """Nodes with an incoming edge and no outgoing one (where driving can go on)."""
        has_out = {u for u, _ in self.edges}
        return sorted({v for _, v in self.edges} - has_out)

    def heading_into(self, node: int) -> float:
        """Direction (radians, image axes) of the mean incoming edge of ``node``."""
        x, y = self.position(node)
        dirs = []
        for u, v in self.edges:
            if v == node:
                px, py = self.position(u)
                dirs.append((x - px, y - py))
        d = np.sum(dirs, axis=0)
        return math.atan2(float(d[1]), float(d[0]))


def _angle(a: float, b: float) -> float:
    return abs((a - b + math.pi) % (2 * math.pi) - math.pi)


def _headings_in(graph: nx.DiGraph, node) -> list[float]:
    """Lane directions at ``node`` of a graph with ``pos``: to successors, from predecessors."""
    p = graph.nodes[node]["pos"]
    out = []
    for v in graph.successors(node):
        q = graph.nodes[v]["pos"]
        out.append(math.atan2(float(q[1] - p[1]), float(q[0] - p[0])))
    for u in graph.predecessors(node):
        q = graph.nodes[u]["pos"]
        out.append(math.atan2(float(p[1] - q[1]), float(p[0] - q[0])))
    return out
