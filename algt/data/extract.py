"""Cutting a successor-LGP sample out of a world: the geometry of its extraction.

Geometry (pixels, 0.15 m/px). The *world* is a large raster (city image or synthetic world) with
a directed lane graph whose node ``pos`` is ``[x, y]`` in world pixels (x right, y down). An ego
pose ``(x, y, heading)`` (heading = atan2(dy, dx) of the driving direction in world pixels) defines
the 512x512 *context* crop, rotated so that the ego faces up (towards row 0) and placed at context
pixel ``(256, 383)``; the ROI is the central 256x256 of the context, so the ego is at ROI pixel
``(128, 255)``.

:func:`extract_sample` makes a :class:`algt.data.sample.Sample` (its files: :mod:`algt.data.sample`).
"""

from __future__ import annotations

import math
from typing import Callable, Hashable, Iterator

import cv2
import networkx as nx
import numpy as np

from algt.data.sample import Sample
from algt.graph import CONTEXT_SIZE, ROI_OFFSET, ROI_SIZE

__all__ = [
    "EGO_CONTEXT_XY",
    "ego_affine",
    "warp_window",
    "graph_to_frame",
    "crop_to_roi",
    "bfs_relabel",
    "sdf_from_mask",
    "sdf_from_graph",
    "node_heading",
    "noisy_pose",
    "SampleRejected",
    "extract_sample",
    "offlane_poses",
    "extract_offlane_sample",
    "SplitQuota",
]

EGO_CONTEXT_XY = (CONTEXT_SIZE / 2, CONTEXT_SIZE / 2 + ROI_SIZE / 2 - 1)  # (256, 383)
SDF_CLIP_PX = 20.0
SDF_LINE_PX = 3
SUCCESSOR_RADIUS_PX = 300.0
CONTEXT_RADIUS_PX = 500.0
OFFLANE_MIN_DISTANCE_PX = 30.0  # an off-lane pose: this far from every lane centre line (4.5 m, a lane and a half)

# A reader returns the world window [y0:y1, x0:x1] (zero outside the world), as a numpy array.
WindowReader = Callable[[int, int, int, int], np.ndarray]


# ----------------------------------------------------------------------------- geometry

def ego_affine(x: float, y: float, heading: float) -> np.ndarray:
    """2x3 affine matrix world px -> context px: ego at (256, 383), heading pointing up."""
    # Rotate by -(heading + pi/2) so that the direction (cos h, sin h) becomes (0, -1).
    a = -(heading + math.pi / 2)
    c, s = math.cos(a), math.sin(a)
    rot = np.array([[c, -s], [s, c]])
    t = np.asarray(EGO_CONTEXT_XY) - rot @ np.array([x, y])
    return np.hstack([rot, t[:, None]])


def _apply(m: np.ndarray, xy: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    return xy @ m[:, :2].T + m[:, 2]


def warp_window(reader: WindowReader, m: np.ndarray, size: int = CONTEXT_SIZE,
                interpolation: int = cv2.INTER_LINEAR) -> np.ndarray:
    """Warp the world through ``m`` (world -> output px) into a ``size`` x ``size`` image.

    Only the world window that covers the output is read (memory stays bounded for huge worlds).
    """
    inv = cv2.invertAffineTransform(m)
    corners = _apply(inv, np.array([[0, 0], [size, 0], [0, size], [size, size]], dtype=np.float64))
    x0, y0 = np.floor(corners.min(axis=0)).astype(int) - 2
    x1, y1 = np.ceil(corners.max(axis=0)).astype(int) + 2
    window = np.ascontiguousarray(reader(int(x0), int(y0), int(x1), int(y1)))
    shifted = m.copy()
    shifted[:, 2] += m[:, :2] @ np.array([x0, y0], dtype=np.float64)
    return cv2.warpAffine(window, shifted, (size, size), flags=interpolation,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=0)


def array_reader(array: np.ndarray) -> WindowReader:
    """A :data:`WindowReader` over an in-memory (or memory-mapped) array (H, W[, C])."""
    h, w = array.shape[:2]

    def read(x0: int, y0: int, x1: int, y1: int) -> np.ndarray:
        out = np.zeros((y1 - y0, x1 - x0) + array.shape[2:], dtype=array.dtype)
        sx0, sy0, sx1, sy1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if sx1 > sx0 and sy1 > sy0:
            out[sy0 - y0:sy1 - y0, sx0 - x0:sx1 - x0] = array[sy0:sy1, sx0:sx1]
        return out

    return read


def reach_distances(graph: nx.DiGraph, start: Hashable, radius: float) -> dict:
    """``{node: path length px}`` of the nodes reachable from ``start`` within ``radius``, in
    Dijkstra order (the nodes within a smaller radius come first, in the same order)."""
    return nx.single_source_dijkstra_path_length(graph, start, cutoff=radius, weight=_edge_length(graph))


def _edge_length(graph: nx.DiGraph):
    node = graph.nodes

    def length(u, v, _data):
        d = np.asarray(node[u]["pos"], dtype=np.float64) - np.asarray(node[v]["pos"], dtype=np.float64)
        return math.sqrt(d.dot(d))  # = np.linalg.norm(d), without its overhead
    return length


def graph_to_frame(graph: nx.DiGraph, m: np.ndarray, offset: float = 0.0) -> nx.DiGraph:
    """Copy of ``graph`` with every ``pos`` mapped through ``m`` and shifted by ``-offset``."""
    out = nx.DiGraph()
    nodes = list(graph.nodes)
    if nodes:
        xy = _apply(m, np.array([graph.nodes[n]["pos"][:2] for n in nodes])) - offset
        for n, p in zip(nodes, xy):
            out.add_node(n, pos=p.astype(np.float64))
    out.add_edges_from(graph.edges)
    return out


def crop_to_roi(graph: nx.DiGraph, size: int = ROI_SIZE) -> nx.DiGraph:
    """Keep the nodes with 0 <= x, y < size (edges between kept nodes stay)."""
    keep = [n for n, p in graph.nodes(data="pos") if 0 <= p[0] < size and 0 <= p[1] < size]
    return graph.subgraph(keep).copy()


def bfs_relabel(graph: nx.DiGraph, start: Hashable | None) -> nx.DiGraph:
    """Renumber nodes 0..N-1 in BFS order from ``start``; other components follow, each from
    its root nearest the ego ROI position (128, 255)."""
    order: list = []
    seen: set = set()
    undirected = graph.to_undirected(as_view=True)
    ego = np.array([ROI_SIZE / 2, ROI_SIZE - 1.0])

    def root_key(n):
        return (graph.in_degree(n) != 0, float(np.sum((graph.nodes[n]["pos"] - ego) ** 2)))

    seeds = [start] if start is not None and start in graph else []
    seeds += sorted((n for n in graph.nodes if n != start), key=root_key)
    for seed in seeds:
        if seed in seen:
            continue
        for n in [seed] + [v for _, v in nx.bfs_edges(graph, seed)]:
            if n not in seen:
                seen.add(n)
                order.append(n)
        for n in nx.node_connected_component(undirected, seed):  # predecessors of a non-root seed
            if n not in seen:
                seen.add(n)
                order.append(n)
    mapping = {n: i for i, n in enumerate(order)}
    out = nx.DiGraph()
    for n in order:
        out.add_node(mapping[n], pos=np.asarray(graph.nodes[n]["pos"], dtype=np.float64))
    out.add_edges_from((mapping[u], mapping[v]) for u, v in graph.edges)
    return out


def sdf_from_mask(mask: np.ndarray) -> np.ndarray:
    """Soft distance target from a lane mask (nonzero = centre line): 255*(1-min(d,20)/20), uint8.

    The distance transform runs only on the bounding box of the lines grown by a margin: the
    5x5 chamfer distance is at least the Chebyshev distance, so every pixel outside is >= 20 px
    away (target 0), and a shortest chamfer path inside the box never leaves it.
    """
    out = np.zeros(mask.shape, np.uint8)
    lines = (mask > 0).view(np.uint8)
    x, y, w, h = cv2.boundingRect(lines)
    if w == 0 or h == 0:
        return out
    m = int(SDF_CLIP_PX) + 2
    x0, y0 = max(x - m, 0), max(y - m, 0)
    x1, y1 = min(x + w + m, mask.shape[1]), min(y + h + m, mask.shape[0])
    free = cv2.threshold(lines[y0:y1, x0:x1], 0, 255, cv2.THRESH_BINARY_INV)[1]
    dist = cv2.distanceTransform(free, cv2.DIST_L2, 5)
    # the same float32 operations as 255 * (1 - min(d, clip) / clip), in place
    np.minimum(dist, SDF_CLIP_PX, out=dist)
    np.divide(dist, SDF_CLIP_PX, out=dist)
    np.subtract(1.0, dist, out=dist)
    np.multiply(dist, 255.0, out=dist)
    out[y0:y1, x0:x1] = np.round(dist, out=dist)
    return out


def draw_graph_mask(graph: nx.DiGraph, size: int = CONTEXT_SIZE, thickness: int = SDF_LINE_PX) -> np.ndarray:
    """Edges of ``graph`` (pos in output px) drawn as ``thickness``-px lines on a uint8 canvas."""
    if graph.number_of_edges() == 0:
        return np.zeros((size, size), dtype=np.uint8)
    pos = graph.nodes
    segments = np.array([(pos[u]["pos"][:2], pos[v]["pos"][:2]) for u, v in graph.edges], dtype=np.float64)
    return draw_segments_mask(segments, size, thickness)


def draw_segments_mask(segments: np.ndarray, size: int = CONTEXT_SIZE, thickness: int = SDF_LINE_PX) -> np.ndarray:
    """Line segments (E, 2, 2) [[x0, y0], [x1, y1]] in output px drawn ``thickness`` px wide, uint8."""
    canvas = np.zeros((size, size), dtype=np.uint8)
    shift = 4  # sub-pixel precision
    fixed = np.round(segments * (1 << shift))
    fixed = fixed[np.all(np.abs(fixed) < (1 << 30), axis=(1, 2))].astype(np.int32)
    if len(fixed):  # one polyline per segment: each drawn exactly as cv2.line draws it
        cv2.polylines(canvas, list(fixed), False, 255, thickness, cv2.LINE_8, shift)
    return canvas


def sdf_from_graph(graph: nx.DiGraph, size: int = CONTEXT_SIZE) -> np.ndarray:
    """SDF target of a graph already in context pixels."""
    return sdf_from_mask(draw_graph_mask(graph, size))


def node_heading(graph: nx.DiGraph, node: Hashable) -> float:
    """Driving direction at ``node``: angle of its first outgoing edge (else incoming), radians."""
    p = np.asarray(graph.nodes[node]["pos"], dtype=np.float64)
    succ = list(graph.successors(node))
    if succ:
        d = np.asarray(graph.nodes[succ[0]]["pos"]) - p
    else:
        pred = list(graph.predecessors(node))
        if not pred:
            raise ValueError(f"node {node!r} has no edges: no heading")
        d = p - np.asarray(graph.nodes[pred[0]]["pos"])
    return math.atan2(float(d[1]), float(d[0]))


def noisy_pose(graph: nx.DiGraph, node: Hashable, rng: np.random.Generator,
               sigma_px: float = 5.0, sigma_rad: float = 0.3) -> tuple[float, float, float]:
    """Ego pose on ``node`` heading along its lane, plus Gaussian pose noise (5 px, 0.3 rad)."""
    x, y = np.asarray(graph.nodes[node]["pos"], dtype=np.float64)[:2]
    h = node_heading(graph, node)
    dx, dy, dh = rng.normal(0.0, [sigma_px, sigma_px, sigma_rad])
    return float(x + dx), float(y + dy), float(h + dh)


class SampleRejected(ValueError):
    """A pose where no sample is cut (too few successor nodes, or refused by ``accept``); the
    message is the reason."""


def extract_sample(
    sample_id: str,
    lane_graph: nx.DiGraph,
    ego_node: Hashable,
    pose: tuple[float, float, float],
    rgb_reader: WindowReader,
    drivable_reader: WindowReader,
    centerline_reader: WindowReader | None = None,
    min_nodes: int = 10,
    accept: Callable[[nx.DiGraph], bool] | None = None,
) -> Sample:
    """Cut one sample at ``pose`` (world px, radians); :class:`SampleRejected` (its message the
    reason) when the pose gives none.

    ``lane_graph`` is the world lane graph (pos in world px). The all-lanes SDF comes from the
    warped ``centerline_reader`` raster when given (real data), else from ``lane_graph`` itself.
    Rejections: fewer than ``min_nodes`` nodes in the ROI, or ``accept(roi_graph)`` false (e.g.
    :meth:`SplitQuota.accept`, asked before the costly images and targets are made).
    """
    m = ego_affine(*pose)
    reach = reach_distances(lane_graph, ego_node, CONTEXT_RADIUS_PX)
    tree = [n for n, d in reach.items() if d <= SUCCESSOR_RADIUS_PX]  # = the 300 px Dijkstra's order
    roi_graph = crop_to_roi(graph_to_frame(lane_graph.subgraph(tree), m, offset=ROI_OFFSET))
    if roi_graph.number_of_nodes() < min_nodes:
        raise SampleRejected(f"only {roi_graph.number_of_nodes()} successor nodes in the ROI (need {min_nodes})")
    if accept is not None and not accept(roi_graph):
        raise SampleRejected("rejected by accept()")
    roi_graph = bfs_relabel(roi_graph, ego_node)

    if centerline_reader is not None:
        lanes = warp_window(centerline_reader, m, interpolation=cv2.INTER_NEAREST)
        sdf_context = sdf_from_mask(lanes)
    else:
        sdf_context = sdf_from_mask(draw_segments_mask(_window_segments(lane_graph, pose, m)))
    return Sample(
        sample_id=sample_id,
        rgb_context=warp_window(rgb_reader, m),
        sdf_context=sdf_context,
        sdf_ego_context=sdf_from_mask(draw_segments_mask(_edge_segments(lane_graph, list(reach), m))),
        drivable=warp_window(drivable_reader, m, interpolation=cv2.INTER_NEAREST),
        graph=roi_graph,
    )


def _edge_segments(graph: nx.DiGraph, nodes: list, m: np.ndarray) -> np.ndarray:
    """Edges of the subgraph induced by ``nodes`` as segments (E, 2, 2) mapped through ``m``."""
    index = {n: i for i, n in enumerate(nodes)}
    xy = _apply(m, np.array([graph.nodes[n]["pos"][:2] for n in nodes], dtype=np.float64).reshape(-1, 2))
    succ = graph.succ
    pairs = [(i, index[v]) for n, i in index.items() for v in succ[n] if v in index]
    if not pairs:
        return np.zeros((0, 2, 2))
    return xy[np.asarray(pairs)]


def _window_segments(graph: nx.DiGraph, pose, m: np.ndarray) -> np.ndarray:
    """Edges of the world graph near the context crop, as context-pixel segments (E, 2, 2)."""
    x, y = pose[:2]
    reach = CONTEXT_SIZE * 0.75 + 50
    near = [n for n, p in graph.nodes(data="pos") if abs(p[0] - x) < reach and abs(p[1] - y) < reach]
    return _edge_segments(graph, near, m)


def offlane_poses(centerlines: np.ndarray, rng: np.random.Generator, margin_px: int = 128,
                  min_distance_px: float = OFFLANE_MIN_DISTANCE_PX) -> Iterator[tuple[float, float, float]]:
    """Endless ego poses ``(x, y, heading)`` (world px, radians) at least ``min_distance_px`` from
    every lane of ``centerlines`` ((H, W) uint8, lane centre lines nonzero), ``margin_px`` inside
    the world, heading uniform: poses from which no lane can be driven. Nothing (an empty
    iterator) where the world has no such place."""
    free = np.where(centerlines > 0, 0, 255).astype(np.uint8)
    dist = cv2.distanceTransform(free, cv2.DIST_L2, 5)
    inner = np.zeros(dist.shape, bool)
    inner[margin_px:dist.shape[0] - margin_px, margin_px:dist.shape[1] - margin_px] = True
    ys, xs = np.nonzero(inner & (dist >= min_distance_px))
    while len(xs):
        i = int(rng.integers(len(xs)))
        dx, dy = rng.random(2) - 0.5  # anywhere in the pixel (its centre at integer coordinates)
        yield float(xs[i] + dx), float(ys[i] + dy), float(rng.uniform(-math.pi, math.pi))


def extract_offlane_sample(sample_id: str, pose: tuple[float, float, float], rgb_reader: WindowReader,
                           drivable_reader: WindowReader, centerline_reader: WindowReader) -> Sample:
    """A sample at a ``pose`` off every lane (:func:`offlane_poses`): the image and lane rasters
    as :func:`extract_sample` cuts them, and an empty successor graph and ego-lane target, so a
    model learns to predict no path where no lane starts."""
    m = ego_affine(*pose)
    lanes = warp_window(centerline_reader, m, interpolation=cv2.INTER_NEAREST)
    return Sample(
        sample_id=sample_id,
        rgb_context=warp_window(rgb_reader, m),
        sdf_context=sdf_from_mask(lanes),
        sdf_ego_context=np.zeros((CONTEXT_SIZE, CONTEXT_SIZE), np.uint8),
        drivable=warp_window(drivable_reader, m, interpolation=cv2.INTER_NEAREST),
        graph=nx.DiGraph(),
    )


class SplitQuota:
    """Keeps the share of samples without a split node at most ``share`` (real data: 12%).

    Samples with a split are always accepted; one without is accepted while accepting it keeps
    the running share at or below ``share``.
    """

    def __init__(self, share: float = 0.12):
        self.share = share
        self.total = 0
        self.without_split = 0

    def accept(self, graph: nx.DiGraph) -> bool:
        has_split = any(graph.out_degree(n) >= 2 for n in graph.nodes)
        if not has_split and (self.without_split + 1) > self.share * (self.total + 1):
            return False
        self.total += 1
        self.without_split += not has_split
        return True
