"""Synthetic road networks and their directed lane graphs (world pixels, 0.15 m/px).

A world is a jittered, rotated grid of junctions. Grid lines are *avenues* (2-3 lanes per
direction, sometimes a median) or *streets* (1-2 lanes, sometimes one-way). Some grid edges are
dropped, which leaves T-junctions and bends; some roads bow into curves of varied radius. Lanes
are offsets of the road centre line (right-hand traffic), trimmed back from each junction and
joined across it by smooth cubic connector lanes (left / straight / right by US rules). Some roads
open a turn pocket before a junction (a lane split): a left-turn lane into the median or a
right-turn lane that widens the road. Some avenues have a highway-style exit before a junction:
the outermost lane diverges into a ramp that bends away from the road across the corner and merges
into the cross street after the junction (an exit and an on-ramp in one; it replaces the right
turn inside the junction). Lane centre lines are resampled to about
13.3 px (2 m) node spacing, like the UrbanLaneGraph annotations.

Everything here is geometry: :mod:`algt.data.synthetic.render` paints it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import networkx as nx
import numpy as np

from algt.graph import wrap_angle
from algt.graph.curves import arc_length, evaluate_bezier, resample_polyline

NODE_SPACING_PX = 13.3  # 2 m, the median edge length of the real annotations
WORLD_SIZE_PX = 2304
EGO_MARGIN_PX = 470  # ego candidates this far from the border: the rotated context stays inside


@dataclass
class Lane:
    """One directed lane centre line between two junctions (or a connector inside one)."""

    points: np.ndarray  # (L, 2) world px, in driving direction
    nodes: list[int] = field(default_factory=list)
    kind: str = "road"  # "road" | "connector" | "pocket" | "ramp"


@dataclass
class Road:
    """A two-way or one-way road between junctions ``a`` and ``b``."""

    a: int
    b: int
    centre: np.ndarray  # (M, 2) dense centre line from junction a to junction b, world px
    lanes_ab: int  # lanes driving a -> b
    lanes_ba: int
    lane_width: float  # px
    median: float  # px between the two directions (0: double yellow line)
    avenue: bool
    crosswalks: bool
    # filled by build_world: lanes[direction][i], direction "ab" / "ba", i = 0 innermost
    lanes: dict[str, list[Lane]] = field(default_factory=dict)
    trim: tuple[float, float] = (0.0, 0.0)  # setback at a and b (px of arc length)
    pockets: dict[str, Lane] = field(default_factory=dict)  # "left" / "right" turn lanes at the b end (ab)
    ramps: dict[str, Lane] = field(default_factory=dict)  # exit ramp at the end of direction "ab" / "ba"

    base: np.ndarray | None = None  # (K, 2) centre line between the two setbacks

    @property
    def one_way(self) -> bool:
        return self.lanes_ab == 0 or self.lanes_ba == 0

    @property
    def half_width(self) -> float:
        if self.one_way:
            return max(self.lanes_ab, self.lanes_ba) * self.lane_width / 2
        return self.median / 2 + max(self.lanes_ab, self.lanes_ba) * self.lane_width

    def offsets(self, direction: str) -> list[float]:
        """Signed lateral offsets (px, + = right of a->b) of the lanes of ``direction``."""
        n = self.lanes_ab if direction == "ab" else self.lanes_ba
        sign = 1.0 if direction == "ab" else -1.0
        if self.one_way:  # one-way: lanes centred on the road
            return [sign * ((i + 0.5) * self.lane_width - n * self.lane_width / 2) for i in range(n)]
        return [sign * (self.median / 2 + (i + 0.5) * self.lane_width) for i in range(n)]


@dataclass
class World:
    """Geometry of one world: junctions, roads, lanes, lane graph, parking lots."""

    size: int
    angle: float  # grid orientation, radians (buildings align with it)
    junctions: np.ndarray  # (J, 2) world px
    roads: list[Road]
    connectors: list[Lane]
    lane_graph: nx.DiGraph  # node pos = float64 [x, y] world px
    parking: list[np.ndarray]  # polygons (K, 2) world px, drivable without lanes
    stop_lines: list[tuple[np.ndarray, np.ndarray, float]]  # (point, unit direction, width px)
    ego_candidates: list[int]  # lane nodes usable as ego start

    def lanes(self) -> list[Lane]:
        out = [lane for r in self.roads for d in ("ab", "ba") for lane in r.lanes.get(d, [])]
        out += [p for r in self.roads for p in r.pockets.values()]
        out += [p for r in self.roads for p in r.ramps.values()]
        return out + self.connectors


# ----------------------------------------------------------------------------- helpers

def _normals(points: np.ndarray) -> np.ndarray:
    """Unit right-hand normals (x right, y down) of a polyline (M, 2): rotate the tangent +90 deg."""
    t = np.gradient(points, axis=0)
    t /= np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-9)
    return np.stack([-t[:, 1], t[:, 0]], axis=1)


def _cut(points: np.ndarray, s0: float, s1: float) -> np.ndarray:
    """Part of a polyline between arc lengths ``s0`` and ``s1`` (interpolated ends)."""
    s = arc_length(points)
    inner = (s > s0) & (s < s1)
    x0 = np.interp(s0, s, points[:, 0]), np.interp(s0, s, points[:, 1])
    x1 = np.interp(s1, s, points[:, 0]), np.interp(s1, s, points[:, 1])
    return np.vstack([np.array(x0)[None], points[inner], np.array(x1)[None]])


def _resample_spacing(points: np.ndarray, spacing: float = NODE_SPACING_PX) -> np.ndarray:
    length = float(arc_length(points)[-1])
    return resample_polyline(points, max(2, int(round(length / spacing)) + 1))


def _heading(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _end_direction(points: np.ndarray, at_end: bool) -> np.ndarray:
    d = points[-1] - points[-3] if at_end else points[2] - points[0]
    return d / max(float(np.linalg.norm(d)), 1e-9)


def connector_curve(p0: np.ndarray, d0: np.ndarray, p1: np.ndarray, d1: np.ndarray) -> np.ndarray:
    """Smooth cubic from ``p0`` leaving along unit ``d0`` to ``p1`` arriving along unit ``d1``: (64, 2)."""
    k = 0.42 * float(np.linalg.norm(p1 - p0))
    return evaluate_bezier(np.stack([p0, p0 + k * d0, p1 - k * d1, p1]), 64)


# ----------------------------------------------------------------------------- network

def _road_network(rng: np.random.Generator, size: int) -> tuple[float, np.ndarray, list[Road]]:
    """Junctions on a jittered rotated grid and the roads between them (not yet trimmed)."""
    angle = rng.uniform(0, math.pi / 2)
    sx, sy = rng.uniform(330, 560), rng.uniform(330, 560)
    half = size * 0.6  # the grid overhangs the world so that roads leave it at the border
    nx_, ny_ = int(2 * half / sx) + 2, int(2 * half / sy) + 2
    c, s = math.cos(angle), math.sin(angle)
    col_avenue = rng.random(nx_) < 0.4
    row_avenue = rng.random(ny_) < 0.4
    index, junctions = {}, []
    for i in range(nx_):
        for j in range(ny_):
            u = -half + i * sx + rng.normal(0, 6)
            v = -half + j * sy + rng.normal(0, 6)
            junctions.append([size / 2 + c * u - s * v, size / 2 + s * u + c * v])
            index[i, j] = len(junctions) - 1
    junctions = np.asarray(junctions)

    def lanes_for(avenue: bool) -> tuple[int, int, float, bool]:
        if avenue:
            n = int(rng.choice([2, 3], p=[0.7, 0.3]))
            return n, n, (float(rng.uniform(22, 34)) if rng.random() < 0.4 else 0.0), True
        n = int(rng.choice([1, 2], p=[0.55, 0.45]))
        if rng.random() < 0.12:  # one-way street
            return (n + 1, 0, 0.0, False) if rng.random() < 0.5 else (0, n + 1, 0.0, False)
        return n, n, 0.0, False

    line_style = {}
    roads: list[Road] = []
    candidates = []
    for i in range(nx_):
        for j in range(ny_):
            if i + 1 < nx_:
                candidates.append((index[i, j], index[i + 1, j], ("row", j), row_avenue[j]))
            if j + 1 < ny_:
                candidates.append((index[i, j], index[i, j + 1], ("col", i), col_avenue[i]))
    keep = [avenue or rng.random() >= 0.18 for _, _, _, avenue in candidates]  # drops: T-junctions, bends
    for (a, b, line, avenue), kept in zip(candidates, keep):
        if not kept:
            continue
        if line not in line_style:
            line_style[line] = lanes_for(bool(avenue))
        n_ab, n_ba, median, is_avenue = line_style[line]
        pa, pb = junctions[a], junctions[b]
        d = pb - pa
        normal = np.array([-d[1], d[0]]) / max(float(np.linalg.norm(d)), 1e-9)
        bow = rng.normal(0, 0.14) * float(np.linalg.norm(d)) if rng.random() < 0.25 else 0.0
        ctrl = np.stack([pa, pa + d / 3 + bow * normal, pa + 2 * d / 3 + bow * normal, pb])
        centre = evaluate_bezier(ctrl, 160)
        roads.append(Road(a=a, b=b, centre=centre, lanes_ab=n_ab, lanes_ba=n_ba,
                          lane_width=float(rng.uniform(21.0, 24.5)), median=median, avenue=is_avenue,
                          crosswalks=bool(rng.random() < 0.45)))
    return angle, junctions, roads


def _setbacks(roads: list[Road]) -> None:
    """Trim each road back from its junctions far enough for the connector lanes."""
    incident: dict[int, list[Road]] = {}
    for r in roads:
        incident.setdefault(r.a, []).append(r)
        incident.setdefault(r.b, []).append(r)
    for r in roads:
        trims = []
        for j in (r.a, r.b):
            others = incident[j]
            if len(others) <= 1:
                trims.append(0.0)
                continue
            widest = max(o.half_width for o in others)
            trims.append(widest + (30.0 if len(others) > 2 else 8.0) + (22.0 if r.crosswalks else 0.0))
        r.trim = (trims[0], trims[1])


def _make_lanes(road: Road) -> None:
    length = float(arc_length(road.centre)[-1])
    s0, s1 = road.trim
    if length - s0 - s1 < 3 * NODE_SPACING_PX:
        road.lanes = {"ab": [], "ba": []}
        return
    base = _cut(road.centre, s0, length - s1)
    road.base = base
    normal = _normals(base)
    for direction in ("ab", "ba"):
        lanes = []
        for off in road.offsets(direction):
            pts = base + off * normal
            if direction == "ba":
                pts = pts[::-1].copy()
            lanes.append(Lane(points=_resample_spacing(pts)))
        road.lanes[direction] = lanes


def _add_pockets(road: Road, rng: np.random.Generator) -> None:
    """Turn pockets at the b end of the a->b lanes: a left one splits off the innermost lane into
    the median, a right one splits off the outermost lane and widens the road by a lane."""
    lanes = road.lanes.get("ab") or []
    if not lanes:
        return
    if road.lanes_ba > 0 and road.median >= 20.0 and rng.random() < 0.6:
        road.pockets["left"] = _pocket(lanes[0].points, -0.95 * road.median, rng)
    if road.lanes_ab >= 2 and rng.random() < 0.3:
        road.pockets["right"] = _pocket(lanes[-1].points, road.lane_width, rng)


def _pocket(parent: np.ndarray, shift_px: float, rng: np.random.Generator) -> Lane:
    """Lane that leaves ``parent`` (L, 2) 8-11 nodes before its end, drifting ``shift_px`` sideways
    (+ = right of the driving direction) within about three nodes."""
    start = max(len(parent) - int(rng.integers(8, 12)), 1)
    base = parent[start - 1:]
    shift = shift_px * np.clip(np.linspace(-0.25, 1.6, len(base)), 0, 1)[:, None]
    points = base + shift * _normals(base)
    points[0] = parent[start - 1]
    return Lane(points=points, kind="pocket")


EXIT_RAMP_SHARE = 0.3  # of the avenue approaches that could have one


def _add_exit_ramps(incident: dict[int, list[Road]], rng: np.random.Generator) -> list[tuple[Lane, Lane, int, Lane, int]]:
    """Highway-style exits: on avenue approaches with a straight and a right option, the outermost
    lane diverges 9-11 nodes before the road ends into a ramp (smooth cubic) that merges into the
    outermost lane of the road to the right 4-6 nodes after it starts.

    Returns ``(ramp, parent lane, diverge index, target lane, merge index)`` per ramp, the indices
    into the lanes' points (their node ids exist only once the lane graph is built)."""
    joins = []
    for j, inc in incident.items():
        if len(inc) < 3:
            continue
        for r_in in inc:
            direction = "ab" if r_in.b == j else "ba"
            lanes_in = r_in.lanes.get(direction, [])
            if (not r_in.avenue or len(lanes_in) < 2 or (direction == "ab" and "right" in r_in.pockets)
                    or rng.random() >= EXIT_RAMP_SHARE):
                continue
            options = _turn_options(j, r_in, inc)
            if "straight" not in options or "right" not in options:
                continue
            parent_lane, target_lane = lanes_in[-1], options["right"][1][-1]
            parent, target = parent_lane.points, target_lane.points
            if len(parent) < 14 or len(target) < 10:
                continue
            i0 = len(parent) - int(rng.integers(9, 12))
            i1 = int(rng.integers(4, 7))
            curve = connector_curve(parent[i0], _direction_at(parent, i0), target[i1], _direction_at(target, i1))
            points = _resample_spacing(curve)
            points[0], points[-1] = parent[i0], target[i1]
            r_in.ramps[direction] = Lane(points=points, kind="ramp")
            joins.append((r_in.ramps[direction], parent_lane, i0, target_lane, i1))
    return joins


def _direction_at(points: np.ndarray, i: int) -> np.ndarray:
    d = points[min(i + 1, len(points) - 1)] - points[max(i - 1, 0)]
    return d / max(float(np.linalg.norm(d)), 1e-9)


def _turn_type(delta: float, degree: int) -> str | None:
    if abs(delta) > math.radians(150):
        return None
    if degree == 2 or abs(delta) < math.radians(35):
        return "straight"
    return "right" if delta > 0 else "left"


def _turn_options(j: int, r_in: Road, incident: list[Road]) -> dict[str, tuple[Road, list[Lane]]]:
    """``{"left" | "straight" | "right": (road, its lanes leaving j)}`` for lanes arriving on ``r_in``."""
    lanes_in = r_in.lanes.get("ab" if r_in.b == j else "ba", [])
    options: dict[str, tuple[Road, list[Lane]]] = {}
    if not lanes_in:
        return options
    h_in = _heading(_end_direction(lanes_in[0].points, at_end=True))
    for r_out in incident:
        if r_out is r_in:
            continue
        lanes_out = r_out.lanes.get("ab" if r_out.a == j else "ba", [])
        if not lanes_out:
            continue
        delta = wrap_angle(_heading(_end_direction(lanes_out[0].points, at_end=False)) - h_in)
        kind = _turn_type(delta, len(incident))
        if kind is not None and kind not in options:
            options[kind] = (r_out, lanes_out)
    return options


def _connect_junction(j: int, incident: list[Road]) -> list[tuple[Lane, Lane]]:
    """Pairs (incoming lane, outgoing lane) joined across junction ``j``."""
    pairs = []
    for r_in in incident:
        direction = "ab" if r_in.b == j else "ba"
        lanes_in = r_in.lanes.get(direction, [])
        if not lanes_in:
            continue
        pockets = r_in.pockets if r_in.b == j else {}
        options = _turn_options(j, r_in, incident)
        n = len(lanes_in)
        if "straight" in options:
            out = options["straight"][1]
            for i, lane in enumerate(lanes_in):
                pairs.append((lane, out[min(i, len(out) - 1)]))
            for k in range(n, len(out)):  # lane added after the junction: a split of the outermost
                pairs.append((lanes_in[-1], out[k]))
        if "right" in options and direction not in r_in.ramps:  # an exit ramp replaces the right turn
            pairs.append((pockets.get("right", lanes_in[-1]), options["right"][1][-1]))
        if "left" in options:
            pairs.append((pockets.get("left", lanes_in[0]), options["left"][1][0]))
        connected = {id(a) for a, _ in pairs}
        for i, lane in enumerate(lanes_in):  # T stem: unconnected inner lanes left, outer right
            if id(lane) in connected or not options:
                continue
            kind = "left" if ("left" in options and (i < n / 2 or "right" not in options)) else "right"
            if kind in options:
                out = options[kind][1]
                pairs.append((lane, out[0] if kind == "left" else out[-1]))
    return pairs


def build_world(rng: np.random.Generator, size: int = WORLD_SIZE_PX) -> World:
    """Sample one world's geometry and lane graph."""
    angle, junctions, roads = _road_network(rng, size)
    _setbacks(roads)
    incident: dict[int, list[Road]] = {}
    for r in roads:
        incident.setdefault(r.a, []).append(r)
        incident.setdefault(r.b, []).append(r)
        _make_lanes(r)
        _add_pockets(r, rng)
    ramp_joins = _add_exit_ramps(incident, rng)

    graph = nx.DiGraph()
    counter = iter(range(10 ** 9))

    def add_lane_nodes(lane: Lane) -> None:
        lane.nodes = []
        for p in lane.points:
            n = next(counter)
            graph.add_node(n, pos=np.asarray(p, dtype=np.float64))
            lane.nodes.append(n)
        graph.add_edges_from(zip(lane.nodes[:-1], lane.nodes[1:]))

    stop_lines = []
    for r in roads:
        for lanes in r.lanes.values():
            for lane in lanes:
                add_lane_nodes(lane)
        for side, pocket in r.pockets.items():
            parent = r.lanes["ab"][0 if side == "left" else -1]
            # The pocket's first point is the parent lane node it splits from.
            pocket.nodes = [parent.nodes[len(parent.points) - len(pocket.points)]]
            for p in pocket.points[1:]:
                n = next(counter)
                graph.add_node(n, pos=np.asarray(p, dtype=np.float64))
                pocket.nodes.append(n)
            graph.add_edges_from(zip(pocket.nodes[:-1], pocket.nodes[1:]))

    for ramp, parent, i0, target, i1 in ramp_joins:
        ramp.nodes = [parent.nodes[i0]]
        for p in ramp.points[1:-1]:
            n = next(counter)
            graph.add_node(n, pos=np.asarray(p, dtype=np.float64))
            ramp.nodes.append(n)
        ramp.nodes.append(target.nodes[i1])
        graph.add_edges_from(zip(ramp.nodes[:-1], ramp.nodes[1:]))

    connectors = []
    for j, inc in incident.items():
        if len(inc) < 2:
            continue
        for lane_in, lane_out in _connect_junction(j, inc):
            p0, p1 = lane_in.points[-1], lane_out.points[0]
            curve = connector_curve(p0, _end_direction(lane_in.points, True), p1,
                                    _end_direction(lane_out.points, False))
            pts = _resample_spacing(curve)
            conn = Lane(points=pts, kind="connector")
            conn.nodes = [lane_in.nodes[-1]]
            for p in pts[1:-1]:
                n = next(counter)
                graph.add_node(n, pos=np.asarray(p, dtype=np.float64))
                conn.nodes.append(n)
            conn.nodes.append(lane_out.nodes[0])
            graph.add_edges_from(zip(conn.nodes[:-1], conn.nodes[1:]))
            connectors.append(conn)
        for r in inc if len(inc) > 2 else ():
            lanes_in = r.lanes.get("ab" if r.b == j else "ba", [])
            for lane in lanes_in:
                stop_lines.append((lane.points[-1], _end_direction(lane.points, True), r.lane_width))
            for pocket in (r.pockets.values() if r.b == j else ()):
                stop_lines.append((pocket.points[-1], _end_direction(pocket.points, True), r.lane_width))

    parking = _parking_lots(rng, roads, size)
    lo, hi = EGO_MARGIN_PX, size - EGO_MARGIN_PX
    candidates = [n for n, p in graph.nodes(data="pos")
                  if lo <= p[0] < hi and lo <= p[1] < hi and graph.out_degree(n) > 0]
    return World(size=size, angle=angle, junctions=junctions, roads=roads, connectors=connectors,
                 lane_graph=graph, parking=parking, stop_lines=stop_lines, ego_candidates=candidates)


def _parking_lots(rng: np.random.Generator, roads: list[Road], size: int) -> list[np.ndarray]:
    """A few rectangles beside roads: drivable (asphalt) without lanes."""
    lots = []
    for r in roads:
        if rng.random() > 0.12 or len(r.centre) < 10:
            continue
        k = int(rng.integers(len(r.centre) // 4, 3 * len(r.centre) // 4))
        p = r.centre[k]
        t = r.centre[min(k + 1, len(r.centre) - 1)] - r.centre[max(k - 1, 0)]
        t /= max(float(np.linalg.norm(t)), 1e-9)
        nrm = np.array([-t[1], t[0]]) * (1 if rng.random() < 0.5 else -1)
        near = r.half_width + 40.0
        depth, width = rng.uniform(90, 180), rng.uniform(100, 220)
        corners = [p + nrm * near - t * width / 2, p + nrm * near + t * width / 2,
                   p + nrm * (near + depth) + t * width / 2, p + nrm * (near + depth) - t * width / 2]
        lots.append(np.asarray(corners))
    return lots
