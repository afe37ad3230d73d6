"""How clean a mapped lane graph is against its GT, beyond the benchmark's metrics.

All graphs are DiGraphs with node ``pos`` in the same pixels (0.15 m/px). :func:`map_quality`
measures what the benchmark's GEO/TOPO/APLS fold together:

- ``off_lane``: share of the mapped edges whose midpoint lies more than ``lane_radius`` px from
  every GT lane point;
- ``wrong_way``: share of the mapped edges near a GT lane only in the opposite direction (within
  ``lane_radius`` px of a GT lane point, but of none whose direction is within 90 degrees);
- ``duplicated``: share of the GT lane points (every ``step`` px) passed in their direction, within
  ``lane_radius`` px, by two or more mapped lanes (maximal chains between junctions) that are not
  consecutive: parallel copies of one lane;
- ``cross_links``: share of the mapped edges in their lane's direction whose two ends lie on GT lanes
  that the GT does not connect within ``3 x`` the edge's length plus ``lane_radius`` px:
  links between lanes that do not meet;
- ``jitter_deg_per_10px``: mean absolute turning angle along the mapped lanes, degrees per 10 px of
  lane (the GT's own curvature included; compare with ``gt_jitter_deg_per_10px``);
- ``splits`` / ``merges`` / ``other_junctions`` per km of lane, mapped and GT: nodes with one
  incoming and two or more outgoing edges, the reverse, and any other node of degree >= 3.
"""

from __future__ import annotations

import math

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from algt.graph import wrap_angle
from algt.mapping.gt import lane_points

__all__ = ["map_quality", "lane_chains", "jitter", "junction_counts"]

METRES_PER_PX = 0.15



def _edges(graph: nx.DiGraph) -> tuple[np.ndarray, np.ndarray]:
    pos = graph.nodes(data="pos")
    p = np.array([pos[u][:2] for u, _ in graph.edges], dtype=np.float64).reshape(-1, 2)
    q = np.array([pos[v][:2] for _, v in graph.edges], dtype=np.float64).reshape(-1, 2)
    return p, q


def lane_chains(graph: nx.DiGraph) -> dict[tuple, int]:
    """Edge -> id of its lane chain: edges joined through nodes with one edge in and one out."""
    chain: dict[tuple, int] = {}
    next_id = 0
    for edge in graph.edges:
        if edge in chain:
            continue
        # walk upstream to the chain's first edge
        u, v = edge
        seen = {edge}
        while graph.in_degree(u) == 1 and graph.out_degree(u) == 1:
            w = next(iter(graph.predecessors(u)))
            if (w, u) in seen:
                break  # a closed loop
            seen.add((w, u))
            u, v = w, u
        cur = (u, v)
        while cur not in chain:
            chain[cur] = next_id
            a, b = cur
            if graph.in_degree(b) == 1 and graph.out_degree(b) == 1:
                cur = (b, next(iter(graph.successors(b))))
            else:
                break
        next_id += 1
    return chain


def jitter(graph: nx.DiGraph) -> float:
    """Mean absolute turning angle at the nodes inside lanes (one edge in, one out), in degrees per
    10 px of lane; NaN without such nodes."""
    pos = nx.get_node_attributes(graph, "pos")
    turn = 0.0
    for n in graph.nodes:
        if graph.in_degree(n) == 1 and graph.out_degree(n) == 1:
            u, v = next(iter(graph.predecessors(n))), next(iter(graph.successors(n)))
            a, b = pos[n] - pos[u], pos[v] - pos[n]
            turn += abs(float(wrap_angle(math.atan2(b[1], b[0]) - math.atan2(a[1], a[0]))))
    p, q = _edges(graph)
    length = float(np.hypot(*(q - p).T).sum()) if len(p) else 0.0
    return math.degrees(turn) / length * 10.0 if length > 0 else float("nan")


def junction_counts(graph: nx.DiGraph) -> dict[str, float]:
    """Splits, merges and other junction nodes per km of lane."""
    p, q = _edges(graph)
    km = float(np.hypot(*(q - p).T).sum()) * METRES_PER_PX / 1000.0 if len(p) else 0.0
    splits = merges = other = 0
    for n in graph.nodes:
        i, o = graph.in_degree(n), graph.out_degree(n)
        if i + o < 3:
            continue
        if i == 1 and o >= 2:
            splits += 1
        elif o == 1 and i >= 2:
            merges += 1
        else:
            other += 1
    scale = 1.0 / km if km > 0 else float("nan")
    return {"splits_per_km": splits * scale, "merges_per_km": merges * scale, "other_junctions_per_km": other * scale,
            "lane_km": km}


def map_quality(pred: nx.DiGraph, gt: nx.DiGraph, lane_radius: float = 10.0, step: float = 4.0) -> dict[str, float]:
    """The cleanliness measures of the module docstring for a mapped graph ``pred`` against ``gt``."""
    lane_xy, lane_heading = lane_points(gt, step)
    out: dict[str, float] = {"edges": float(pred.number_of_edges())}
    p, q = _edges(pred)
    if not len(p) or not len(lane_xy):
        return {**out, "off_lane": float("nan"), "wrong_way": float("nan"), "duplicated": float("nan"),
                "cross_links": float("nan"), "jitter_deg_per_10px": float("nan")}
    tree = cKDTree(lane_xy)
    mid, heading = (p + q) / 2, np.arctan2(q[:, 1] - p[:, 1], q[:, 0] - p[:, 0])
    near = tree.query_ball_point(mid, lane_radius)
    off = np.array([not found for found in near])
    along = np.array([bool(found) and bool(np.any(np.abs(wrap_angle(lane_heading[found] - h)) < math.pi / 2))
                      for found, h in zip(near, heading)])
    out["off_lane"] = float(off.mean())
    out["wrong_way"] = float((~off & ~along).mean())
    out["duplicated"] = _duplicated(pred, lane_xy, lane_heading, lane_radius, step)
    out["cross_links"] = _cross_links(pred, gt, p, q, along, lane_radius)
    out["jitter_deg_per_10px"] = jitter(pred)
    out["gt_jitter_deg_per_10px"] = jitter(gt)
    for name, value in junction_counts(pred).items():
        out[name] = value
    for name, value in junction_counts(gt).items():
        out["gt_" + name] = value
    return out


def _duplicated(pred: nx.DiGraph, lane_xy: np.ndarray, lane_heading: np.ndarray, radius: float, step: float) -> float:
    chain = lane_chains(pred)
    pos = pred.nodes(data="pos")
    pts, ids, heads = [], [], []
    for (u, v), cid in chain.items():
        a, b = np.asarray(pos[u][:2], dtype=np.float64), np.asarray(pos[v][:2], dtype=np.float64)
        k = max(int(np.hypot(*(b - a)) / step), 1)
        t = (np.arange(k) + 0.5)[:, None] / k
        pts.append(a + t * (b - a))
        ids.append(np.full(k, cid))
        heads.append(np.full(k, math.atan2(b[1] - a[1], b[0] - a[0])))
    xy, cid, head = np.concatenate(pts), np.concatenate(ids), np.concatenate(heads)
    # chains that follow one another, or leave or enter the same node (the branches of a split,
    # the lanes of a merge), are parts of one lane layout, not copies
    first: dict[int, object] = {}
    last: dict[int, object] = {}
    for (u, v), c in chain.items():
        first.setdefault(c, u)
        last[c] = v

    def related(c: int, o: int) -> bool:
        return first[c] == first[o] or last[c] == last[o] or last[c] == first[o] or last[o] == first[c]

    tree = cKDTree(xy)
    dup = 0
    for found, (x, y), h in zip(tree.query_ball_point(lane_xy, radius), lane_xy, lane_heading):
        if len(found) < 2:
            continue
        ok = np.asarray(found)[np.abs(wrap_angle(head[found] - h)) < math.pi / 4]
        lanes = set(cid[ok].tolist())
        if len(lanes) < 2:
            continue
        lanes = sorted(lanes)
        if any(not related(c, o) for i, c in enumerate(lanes) for o in lanes[i + 1:]):
            dup += 1
    return dup / len(lane_xy)


def _cross_links(pred: nx.DiGraph, gt: nx.DiGraph, p: np.ndarray, q: np.ndarray, along: np.ndarray,
                 radius: float) -> float:
    gt_nodes = list(gt.nodes)
    gt_xy = np.array([gt.nodes[n]["pos"][:2] for n in gt_nodes], dtype=np.float64).reshape(-1, 2)
    if not len(gt_xy) or not along.any():
        return float("nan")
    tree = cKDTree(gt_xy)
    index = {n: i for i, n in enumerate(gt_nodes)}
    roads = nx.Graph()  # the GT's lanes both ways, edge lengths in px
    roads.add_weighted_edges_from((u, v, float(np.hypot(*(gt_xy[index[u]] - gt_xy[index[v]])))) for u, v in gt.edges)
    gt_heading = np.zeros(len(gt_nodes))
    for i, n in enumerate(gt_nodes):
        nxt = next(iter(gt.successors(n)), None)
        a, b = (n, nxt) if nxt is not None else (next(iter(gt.predecessors(n)), n), n)
        d = gt_xy[index[b]] - gt_xy[index[a]]
        gt_heading[i] = math.atan2(d[1], d[0])

    def snap(point, heading):
        """The nearest GT node (within 2 radii) of a lane running like ``heading``."""
        dist, idx = tree.query(point, k=min(8, len(gt_nodes)), distance_upper_bound=2 * radius)
        for d, i in zip(np.atleast_1d(dist), np.atleast_1d(idx)):
            if np.isfinite(d) and abs(float(wrap_angle(gt_heading[i] - heading))) < math.pi / 2:
                return gt_nodes[i], float(d)
        return None, math.inf

    cross = 0
    total = 0
    cache: dict = {}
    for i in np.nonzero(along)[0]:
        length = float(np.hypot(*(q[i] - p[i])))
        heading = math.atan2(q[i][1] - p[i][1], q[i][0] - p[i][0])
        a, du = snap(p[i], heading)
        b, dv = snap(q[i], heading)
        if a is None or b is None:
            continue
        total += 1
        if a == b:
            continue
        limit = 3 * length + radius + du + dv
        if a not in cache:
            cache[a] = nx.single_source_dijkstra_path_length(roads, a, cutoff=limit + 60) if a in roads else {}
        if cache[a].get(b, math.inf) > limit:
            cross += 1
    return cross / total if total else float("nan")
