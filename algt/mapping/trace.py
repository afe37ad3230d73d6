"""One clean lane graph from the lane field: lanes traced along its ridges, joined where they meet.

:func:`trace_lane_graph` takes a finalised :class:`~algt.mapping.field.LaneField` and draws
every lane once:

1. Starts: the field's cells, strongest first, that reach ``seed_strength`` votes in their best
   direction, are stronger in that direction than against it, and are not claimed by a lane
   already traced (no traced node within ``claim_radius`` px with a direction within
   ``claim_angle``).
2. Tracing: from a start, the lane is followed downstream and upstream in steps of ``step`` px.
   Each step moves along the current direction, re-centres on the ridge (the field's maximum
   within ``normal_search`` px across the lane, sub-pixel) and turns towards the field's own
   direction there, at most ``max_turn`` rad per step, so the nodes lie on the centreline at a
   fixed spacing and the polyline is as smooth as the field. A lane ends where the field drops
   below ``stop_strength`` for more than ``gap_steps`` steps, where the opposite direction is
   the stronger one (a lane runs one way), or at the image border.
3. Junctions: a lane that runs into a lane already traced (a node within ``claim_radius`` px,
   direction within ``claim_angle``) ends there and is joined to it: downstream, it merges into
   that node; upstream, it splits from it. That is the topology the predictions vote for: lanes
   meet where their evidence meets.
4. Clean-up: dead-end spurs shorter than ``min_length`` px and components shorter than
   ``2 min_length`` are removed (a faint fragment, not a lane). **Lane changes** are removed: a
   lane from a split to a merge that leaves one lane and joins the lane beside it (at the merge,
   the lane it left runs on within ``lane_change_gap`` px, parallel within ``lane_change_angle``;
   at the split, the lane it joins runs there already, the same way), where without it the split
   and the merge stay linked within ``lane_change_detour`` px (undirected). A lane graph has no lane
   changes, and the benchmark's TOPO walks the graph undirected, so each such link lets the walk
   cross to the next lane: on tune21 they were the most common junctions off every GT junction. A
   lane change that is the graph's only link between two lanes nearby stays: APLS counts a GT
   route without a mapped path as a full miss.

Positions are image pixels, headings radians in image axes (y down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import networkx as nx
import numpy as np
from shapely.geometry import LineString

from algt.graph import wrap_angle
from algt.mapping.field import LaneField

__all__ = ["TraceConfig", "trace_lane_graph"]


@dataclass(frozen=True)
class TraceConfig:
    """Settings of :func:`trace_lane_graph` (px, votes, rad)."""

    step: float = 6.0
    seed_strength: float = 0.6
    stop_strength: float = 0.3
    claim_radius: float = 9.0
    claim_angle: float = 0.6
    join_radius: float = 4.0
    alongside_steps: int = 3
    normal_search: float = 5.0
    max_turn: float = 0.3
    gap_steps: int = 2
    smooth_iterations: int = 10
    spacing: float = 13.0
    min_length: float = 40.0
    lane_change_gap: float = 40.0
    lane_change_angle: float = 0.5
    lane_change_length: float = 300.0
    lane_change_detour: float = 1000.0
    max_lane_steps: int = 5000

    def __post_init__(self):
        for name in ("step", "claim_radius", "claim_angle", "join_radius", "normal_search", "max_turn"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"trace {name} must be a finite number > 0, got {value}")
        for name in ("seed_strength", "stop_strength", "min_length", "lane_change_gap", "lane_change_angle",
                     "lane_change_length", "lane_change_detour"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"trace {name} must be a finite number >= 0, got {value}")
        if self.stop_strength > self.seed_strength:
            raise ValueError(f"trace stop_strength ({self.stop_strength}) must not exceed seed_strength "
                             f"({self.seed_strength})")


class _Nodes:
    """The traced nodes: positions, lane directions, lane of each, and a grid to find neighbours."""

    def __init__(self, radius: float):
        self.radius = radius
        self.xy: list[tuple[float, float]] = []
        self.heading: list[float] = []
        self.lane: list[int] = []
        self.order: list[int] = []  # position along its lane (upstream negative)
        self.grid: dict[tuple[int, int], list[int]] = {}

    def add(self, x: float, y: float, heading: float, lane: int, order: int) -> int:
        node = len(self.xy)
        self.xy.append((x, y))
        self.heading.append(heading)
        self.lane.append(lane)
        self.order.append(order)
        self.grid.setdefault((int(x // self.radius), int(y // self.radius)), []).append(node)
        return node

    def remove(self, node: int) -> None:
        """Take ``node`` out of the neighbour search (a dropped lane end)."""
        x, y = self.xy[node]
        self.grid[(int(x // self.radius), int(y // self.radius))].remove(node)

    def near(self, x: float, y: float, heading: float, max_angle: float, lane: int = -1, order: int = 0,
             min_gap: int = 8, ahead: int = 0) -> int | None:
        """The nearest node within the radius whose direction is within ``max_angle`` of
        ``heading``; nodes of ``lane`` count only ``min_gap`` or more steps away (a loop);
        ``ahead`` +1 / -1: only nodes not behind / not ahead of the point along ``heading``."""
        c, s = math.cos(heading), math.sin(heading)
        cx, cy = int(x // self.radius), int(y // self.radius)
        best, best_d = None, self.radius
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for node in self.grid.get((cx + dx, cy + dy), ()):
                    if self.lane[node] == lane and abs(self.order[node] - order) < min_gap:
                        continue
                    if abs(float(wrap_angle(self.heading[node] - heading))) > max_angle:
                        continue
                    ox, oy = self.xy[node][0] - x, self.xy[node][1] - y
                    if ahead and ahead * (ox * c + oy * s) < -1.0:
                        continue
                    d = math.hypot(ox, oy)
                    if d <= best_d:
                        best, best_d = node, d
        return best


def trace_lane_graph(field: LaneField, config: TraceConfig | None = None) -> nx.DiGraph:
    """The lane graph of a finalised ``field`` (module docstring): nodes ``0..N-1`` with ``pos``
    (float64 ``[x, y]`` image px), edges in the lanes' direction."""
    cfg = config or TraceConfig()
    nodes = _Nodes(cfg.claim_radius)
    edges: list[tuple[int, int]] = []
    seeds_xy, seeds_heading, _ = field.peaks(cfg.seed_strength)
    lane = 0
    for (x, y), heading in zip(seeds_xy, seeds_heading):
        if nodes.near(x, y, heading, cfg.claim_angle) is not None:
            continue
        start = _settle(field, np.array([x, y]), float(heading), cfg)
        if start is None:
            continue
        p, h = start
        if nodes.near(p[0], p[1], h, cfg.claim_angle) is not None:
            continue
        if field.strength(p[None], h)[0] < cfg.seed_strength:
            continue
        lane += 1
        seed = nodes.add(float(p[0]), float(p[1]), h, lane, 0)
        last, join = _follow(field, nodes, p, h, +1, lane, seed, edges, cfg)
        if join is not None:
            edges.append((last, join))
        first, join = _follow(field, nodes, p, h, -1, lane, seed, edges, cfg)
        if join is not None:
            edges.append((join, first))
    graph = nx.DiGraph()
    for i, (x, y) in enumerate(nodes.xy):
        graph.add_node(i, pos=np.array([x, y], dtype=np.float64))
    graph.add_edges_from((u, v) for u, v in edges if u != v)
    _prune(graph, cfg.min_length)
    _remove_lane_changes(graph, cfg)
    _smooth(graph, cfg.smooth_iterations)
    _resample_lanes(graph, cfg.spacing)
    return nx.convert_node_labels_to_integers(graph, ordering="sorted")


def _settle(field: LaneField, p: np.ndarray, heading: float, cfg: TraceConfig):
    """A start moved onto its ridge, with the field's direction there; None where it runs the
    other way."""
    h = field.direction(p[0], p[1], heading)
    x, y = field.ridge(p[0], p[1], h, cfg.normal_search)
    h = field.direction(x, y, h)
    if not _one_way(field, x, y, h):
        return None
    return np.array([x, y]), h


def _one_way(field: LaneField, x: float, y: float, heading: float) -> bool:
    """Whether the field at ``(x, y)`` is stronger along ``heading`` than against it."""
    s = field.strength(np.array([[x, y], [x, y]]), np.array([heading, heading + math.pi]))
    return bool(s[0] > s[1])


def _follow(field: LaneField, nodes: _Nodes, p: np.ndarray, heading: float, sign: int, lane: int,
            seed: int, edges: list, cfg: TraceConfig) -> tuple[int, int | None]:
    """Trace from the seed node downstream (``sign`` +1) or upstream (-1); adds the nodes and
    edges, returns ``(last node, node joined or None)``."""
    prev, cur, h = seed, p, heading
    misses: list[int] = []  # nodes added below the stop strength since the last strong one
    join = None
    alongside = 0  # steps in a row within the claim radius of another lane
    for k in range(1, cfg.max_lane_steps + 1):
        move = h if sign > 0 else h + math.pi
        q = cur + cfg.step * np.array([math.cos(move), math.sin(move)])
        if not (0 <= q[0] < field.width and 0 <= q[1] < field.height):
            break
        q = np.array(field.ridge(q[0], q[1], h, cfg.normal_search))
        d = q - cur
        moved = math.atan2(d[1], d[0]) + (0.0 if sign > 0 else math.pi)
        h_field = field.direction(q[0], q[1], moved)
        h_new = float(wrap_angle(moved + 0.5 * wrap_angle(h_field - moved)))
        h = float(wrap_angle(h + np.clip(wrap_angle(h_new - h), -cfg.max_turn, cfg.max_turn)))
        near = nodes.near(q[0], q[1], h, cfg.claim_angle, lane, sign * k, ahead=sign)
        if near is not None:
            alongside += 1
            gap = math.hypot(nodes.xy[near][0] - q[0], nodes.xy[near][1] - q[1])
            if gap <= cfg.join_radius or alongside >= cfg.alongside_steps:
                join = near  # it runs into (or beside) a lane traced already: one lane from here
                break
        else:
            alongside = 0
        s = field.strength(q[None], h)[0]
        weak = s < cfg.stop_strength or not _one_way(field, q[0], q[1], h)
        if weak and len(misses) >= cfg.gap_steps:
            break
        node = nodes.add(float(q[0]), float(q[1]), h, lane, sign * k)
        edges.append((prev, node) if sign > 0 else (node, prev))
        misses = misses + [node] if weak else []
        prev, cur = node, q
    if misses and join is None:  # the lane ends at its last strong node
        before = _neighbour_before(edges, misses[0], sign)
        drop = set(misses)
        edges[:] = [e for e in edges if e[0] not in drop and e[1] not in drop]
        for node in misses:
            nodes.remove(node)
        prev = before
    return prev, join


def _neighbour_before(edges: list, node: int, sign: int) -> int:
    """The node traced just before ``node`` (its upstream neighbour downstream, and vice versa)."""
    for u, v in reversed(edges):
        if sign > 0 and v == node:
            return u
        if sign < 0 and u == node:
            return v
    raise AssertionError("a traced node without its edge")


def _smooth(graph: nx.DiGraph, iterations: int) -> None:
    """Move each node inside a lane (one edge in, one out) halfway to the mean of its two
    neighbours, ``iterations`` times (junctions and lane ends stay): the ridge's sub-pixel noise
    out, the lane's curvature kept."""
    inner = [n for n in graph.nodes if graph.in_degree(n) == 1 and graph.out_degree(n) == 1]
    if not inner or iterations <= 0:
        return
    index = {n: i for i, n in enumerate(graph.nodes)}
    xy = np.array([graph.nodes[n]["pos"] for n in graph.nodes], dtype=np.float64)
    rows = np.array([index[n] for n in inner])
    before = np.array([index[next(iter(graph.predecessors(n)))] for n in inner])
    after = np.array([index[next(iter(graph.successors(n)))] for n in inner])
    for _ in range(iterations):
        xy[rows] = 0.5 * xy[rows] + 0.25 * (xy[before] + xy[after])
    for n, i in index.items():
        graph.nodes[n]["pos"] = xy[i].copy()


def _lane_chains(graph: nx.DiGraph) -> list[list]:
    """The lanes between junctions and ends as node lists (first and last node a junction, an end
    or, for a closed loop without junction, the same node)."""
    inner = {n for n in graph.nodes if graph.in_degree(n) == 1 and graph.out_degree(n) == 1}
    chains, done = [], set()
    for start in graph.nodes:
        if start in inner:
            continue
        for first in graph.successors(start):
            chain = [start, first]
            while chain[-1] in inner:
                done.add(chain[-1])
                chain.append(next(iter(graph.successors(chain[-1]))))
            chains.append(chain)
    for n in sorted(inner - done):
        if n in done:
            continue
        chain = [n]
        while True:
            done.add(chain[-1])
            chain.append(next(iter(graph.successors(chain[-1]))))
            if chain[-1] == n:
                break
        chains.append(chain)
    return chains


def _resample_lanes(graph: nx.DiGraph, spacing: float) -> None:
    """Redraw every lane between its junctions and ends with nodes at equal distances along it,
    as near ``spacing`` px as its length allows (the ends stay). The benchmark's GEO and TOPO
    densify each edge into points by its own length and walk that point graph, so their values
    depend on the node spacing (the GT graph redrawn every 6 px scores TOPO 0.86 / 0.83 against
    itself); a fixed spacing like the GT's keeps the lanes comparable."""
    if spacing <= 0:
        return
    pos = nx.get_node_attributes(graph, "pos")
    next_id = max(graph.nodes, default=-1) + 1
    for chain in _lane_chains(graph):
        line = LineString([tuple(pos[n][:2]) for n in chain])
        count = max(int(round(line.length / spacing)), 1)
        if len(chain) == count + 1 and chain[0] != chain[-1] and count == 1:
            continue
        graph.remove_nodes_from(chain[1:-1])
        if chain[0] == chain[-1]:
            count = max(count, 3)  # a loop keeps a shape
        previous = chain[0]
        for i in range(1, count):
            point = line.interpolate(i * line.length / count)
            graph.add_node(next_id, pos=np.array([point.x, point.y], dtype=np.float64))
            graph.add_edge(previous, next_id)
            previous, next_id = next_id, next_id + 1
        graph.add_edge(previous, chain[-1])


def _branch_points(graph: nx.DiGraph, pos: dict, start, first, length: float,
                   downstream: bool) -> tuple[np.ndarray, np.ndarray]:
    """The nodes reached from ``start`` through its neighbour ``first``, following every branch
    downstream (or upstream) up to ``length`` px, as ``(xy (K, 2) px, lane heading (K,) rad)``."""
    xy, heading, seen = [], [], set()
    stack = [(start, first, 0.0)]
    while stack:
        u, v, travelled = stack.pop()
        if (u, v) in seen:
            continue
        seen.add((u, v))
        d = pos[v] - pos[u] if downstream else pos[u] - pos[v]
        xy.append(pos[v])
        heading.append(math.atan2(d[1], d[0]))
        travelled += float(np.hypot(d[0], d[1]))
        if travelled < length:
            following = graph.successors(v) if downstream else graph.predecessors(v)
            stack.extend((v, w, travelled) for w in following)
    return np.array(xy, dtype=np.float64).reshape(-1, 2), np.array(heading, dtype=np.float64)


def _beside(graph: nx.DiGraph, pos: dict, anchor, others: list, downstream: bool, probe: np.ndarray,
            heading: float, length: float, cfg: TraceConfig) -> bool:
    """Whether one of the lanes that leave ``anchor`` through ``others`` (followed downstream or
    upstream for ``length`` px) passes beside ``probe``: nearest node more than 4 px and at most
    ``lane_change_gap`` px away, its direction within ``lane_change_angle`` of ``heading``."""
    for first in others:
        xy, lane_heading = _branch_points(graph, pos, anchor, first, length, downstream)
        gaps = np.hypot(*(xy - probe).T)
        i = int(np.argmin(gaps))
        if gaps[i] <= 4.0:
            return False  # the lanes meet again there: not a lane beside
        if gaps[i] <= cfg.lane_change_gap and abs(float(wrap_angle(lane_heading[i] - heading))) <= cfg.lane_change_angle:
            return True
    return False


def _remove_lane_changes(graph: nx.DiGraph, cfg: TraceConfig) -> None:
    """Remove the lanes from a split to a merge (at most ``lane_change_length`` px) that change
    lanes: at the merge, the lane left at the split runs on beside, the way the lane joined runs;
    at the split, the lane joined at the merge runs beside already, the way the lane left runs
    (module docstring, step 4), and, with ``lane_change_detour`` > 0, the split and the merge stay
    linked without it by a path (undirected) of at most that many px. The split and the merge each
    keep their other lanes."""
    if cfg.lane_change_gap <= 0:
        return
    pos = {n: np.asarray(graph.nodes[n]["pos"][:2], dtype=np.float64) for n in graph.nodes}

    def heading(u, v) -> float:
        d = pos[v] - pos[u]
        return math.atan2(d[1], d[0])

    changes = []
    for chain in _lane_chains(graph):
        split, merge = chain[0], chain[-1]
        if split == merge or graph.out_degree(split) < 2 or graph.in_degree(merge) < 2:
            continue
        xy = np.array([pos[n] for n in chain])
        length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
        if length > cfg.lane_change_length:
            continue
        after = next(iter(graph.successors(merge)), None)
        before = next(iter(graph.predecessors(split)), None)
        joined_heading = heading(merge, after) if after is not None else heading(chain[-2], merge)
        left_heading = heading(before, split) if before is not None else heading(split, chain[1])
        reach = length + 40.0
        if (_beside(graph, pos, split, [w for w in graph.successors(split) if w != chain[1]], True, pos[merge],
                    joined_heading, reach, cfg)
                and _beside(graph, pos, merge, [w for w in graph.predecessors(merge) if w != chain[-2]], False,
                            pos[split], left_heading, reach, cfg)):
            changes.append(chain)
    undirected = graph.to_undirected(as_view=True)

    def length(u, v, _) -> float:
        return float(np.hypot(*(pos[u] - pos[v])))

    for chain in changes:
        links = list(zip(chain[:-1], chain[1:]))
        if not all(graph.has_edge(u, v) for u, v in links):
            continue
        graph.remove_edges_from(links)
        if cfg.lane_change_detour > 0:
            reached = nx.single_source_dijkstra_path_length(undirected, chain[0], cutoff=cfg.lane_change_detour,
                                                            weight=length)
            if chain[-1] not in reached:
                graph.add_edges_from(links)  # the only link between these lanes nearby: it stays
                continue
        graph.remove_nodes_from(chain[1:-1])


def _prune(graph: nx.DiGraph, min_length: float) -> None:
    """Remove dead-end spurs shorter than ``min_length`` px (repeatedly) and components shorter
    than ``2 min_length``; drop isolated nodes."""
    if min_length <= 0:
        graph.remove_nodes_from(list(nx.isolates(graph)))
        return
    pos = nx.get_node_attributes(graph, "pos")

    def length(u, v):
        return float(np.hypot(*(pos[u] - pos[v])))

    undirected = graph.to_undirected(as_view=True)
    changed = True
    while changed:
        changed = False
        for end in [n for n in graph.nodes if undirected.degree(n) == 1]:
            if end not in graph or undirected.degree(end) != 1:
                continue
            chain, total, cur, before = [end], 0.0, end, None
            while True:
                nbrs = [m for m in undirected.neighbors(cur) if m != before]
                if len(nbrs) != 1:
                    break
                nxt = nbrs[0]
                total += length(cur, nxt)
                if undirected.degree(nxt) != 2:
                    break
                chain.append(nxt)
                before, cur = cur, nxt
                if total >= min_length:
                    break
            hub = nxt if nbrs else None
            if total < min_length and hub is not None and undirected.degree(hub) >= 3:
                graph.remove_nodes_from(chain)
                changed = True
    for comp in list(nx.weakly_connected_components(graph)):
        total = sum(length(u, v) for u, v in graph.subgraph(comp).edges)
        if total < 2 * min_length:
            graph.remove_nodes_from(comp)
    graph.remove_nodes_from(list(nx.isolates(graph)))
