"""The real-imagery check: the seven UrbanLaneGraph ROI crops of ``../shared/urbanlanegraph/img/``.

Each crop ``X-rgb.png`` (256x256, 0.15 m/px, no context around it) comes with ``X-viz.png``, the
same crop with its successor graph drawn in (anti-aliased green lines about 2 px wide and an
arrowhead at every node). These samples are not in the annotations pickle, so the ground truth is
recovered from the drawing:

1. :func:`overlay_mask` - the pixels whose colour moved towards the overlay green;
2. :func:`thin` - a one-pixel skeleton of that mask (Zhang-Suen thinning);
3. :func:`skeleton_graph` - the union of shortest skeleton paths from the pixel nearest the start
   pose (x=128, y=255) to every skeleton end, dropping branches shorter than ``spur_px`` (the
   arrowheads' wings), directed away from the start and resampled every ``step_px`` pixels.

:func:`score_crop` scores a predicted graph against it with the official metrics
(:func:`algt.metrics.evaluate_graph`) plus lane-pixel precision / recall at 8 and 16 px.
"""

from __future__ import annotations

import heapq
import os
from pathlib import Path

import cv2
import networkx as nx
import numpy as np
from scipy import ndimage

from algt.metrics import evaluate_graph

__all__ = ["OVERLAY_RGB", "START_XY", "PIXEL_RADII", "list_crops", "overlay_mask", "thin", "skeleton_graph",
           "recover_graph", "lane_pixel_scores", "score_crop"]

OVERLAY_RGB = (0, 255, 142)  # the colour the viz overlays draw lanes and nodes in
START_XY = (128.0, 255.0)  # the start pose in ROI pixels (x = column, y = row)
PIXEL_RADII = (8, 16)  # lane-pixel P/R tolerances in pixels (1.2 m and 2.4 m at 0.15 m/px)


def list_crops(img_dir: str | os.PathLike) -> list[tuple[str, Path, Path]]:
    """``[(sample_id, rgb_path, viz_path)]`` of every ``*-rgb.png`` with its ``*-viz.png``, sorted.

    Raises:
        FileNotFoundError: ``img_dir`` has no such pair.
    """
    img_dir = Path(img_dir)
    pairs = []
    for rgb in sorted(img_dir.glob("*-rgb.png")):
        sid = rgb.name.removesuffix("-rgb.png")
        viz = rgb.with_name(f"{sid}-viz.png")
        if viz.is_file():
            pairs.append((sid, rgb, viz))
    if not pairs:
        raise FileNotFoundError(f"{img_dir}: no *-rgb.png with a matching *-viz.png")
    return pairs


def overlay_mask(rgb: np.ndarray, viz: np.ndarray, min_alpha: float = 0.35) -> np.ndarray:
    """(H, W) bool: the pixels where ``viz`` is ``rgb`` blended with :data:`OVERLAY_RGB`.

    The blend weight is the projection of ``viz - rgb`` onto ``green - rgb`` (1 = pure overlay
    colour, 0 = untouched); anti-aliased edges below ``min_alpha`` are left out so the mask is
    about as wide as the drawn line.
    """
    rgb = rgb.astype(np.float32)
    towards = np.asarray(OVERLAY_RGB, np.float32) - rgb
    norm2 = np.maximum((towards ** 2).sum(-1), 1.0)
    alpha = ((viz.astype(np.float32) - rgb) * towards).sum(-1) / norm2
    return alpha >= min_alpha


def _neighbour_stack(img: np.ndarray) -> list[np.ndarray]:
    """The 8 neighbours P2..P9 of every pixel of a padded 0/1 image, clockwise from north."""
    p = np.pad(img, 1)
    h, w = img.shape
    offsets = ((0, 1), (0, 2), (1, 2), (2, 2), (2, 1), (2, 0), (1, 0), (0, 0))
    return [p[r:r + h, c:c + w] for r, c in offsets]


def thin(mask: np.ndarray, max_iter: int = 100) -> np.ndarray:
    """(H, W) bool one-pixel-wide skeleton of ``mask`` (Zhang-Suen thinning, 8-connected)."""
    img = mask.astype(np.uint8).copy()
    for _ in range(max_iter):
        changed = False
        for step in (0, 1):
            n = _neighbour_stack(img)
            count = sum(n)
            transitions = sum(((n[k] == 0) & (n[(k + 1) % 8] == 1)).astype(np.uint8) for k in range(8))
            p2, p4, p6, p8 = n[0], n[2], n[4], n[6]
            if step == 0:
                cond = (p2 * p4 * p6 == 0) & (p4 * p6 * p8 == 0)
            else:
                cond = (p2 * p4 * p8 == 0) & (p2 * p6 * p8 == 0)
            remove = (img == 1) & (count >= 2) & (count <= 6) & (transitions == 1) & cond
            if remove.any():
                img[remove] = 0
                changed = True
        if not changed:
            break
    return img.astype(bool)


def _pixel_adjacency(skeleton: np.ndarray) -> tuple[np.ndarray, dict[int, list[tuple[int, float]]]]:
    """Skeleton pixels as ``(N, 2)`` (x, y) and their 8-neighbour adjacency with step lengths."""
    ys, xs = np.nonzero(skeleton)
    index = -np.ones(skeleton.shape, dtype=np.int64)
    index[ys, xs] = np.arange(len(xs))
    h, w = skeleton.shape
    adj: dict[int, list[tuple[int, float]]] = {i: [] for i in range(len(xs))}
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx == 0 and dy == 0:
                continue
            y2, x2 = ys + dy, xs + dx
            ok = (y2 >= 0) & (y2 < h) & (x2 >= 0) & (x2 < w)
            j = np.full(len(xs), -1)
            j[ok] = index[y2[ok], x2[ok]]
            for i in np.nonzero(j >= 0)[0]:
                adj[int(i)].append((int(j[i]), float(np.hypot(dx, dy))))
    return np.stack([xs, ys], 1).astype(np.float64), adj


def _dijkstra(adj, source: int) -> tuple[dict[int, float], dict[int, int]]:
    dist, parent = {source: 0.0}, {source: -1}
    heap = [(0.0, source)]
    while heap:
        d, i = heapq.heappop(heap)
        if d > dist[i]:
            continue
        for j, step in adj[i]:
            nd = d + step
            if nd < dist.get(j, np.inf):
                dist[j], parent[j] = nd, i
                heapq.heappush(heap, (nd, j))
    return dist, parent


def _smooth_chain(points: np.ndarray, window: int = 5) -> np.ndarray:
    """A pixel staircase ``(N, 2)`` smoothed by a moving average, its two ends kept in place."""
    if len(points) <= window:
        return points
    out = ndimage.uniform_filter1d(points, size=window, axis=0, mode="nearest")
    out[0], out[-1] = points[0], points[-1]
    return out


def _resample(points: np.ndarray, step_px: float) -> np.ndarray:
    """Points every about ``step_px`` along a polyline ``(N, 2)``, both ends included."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(1, int(round(s[-1] / step_px)))
    t = np.linspace(0.0, s[-1], n + 1)
    return np.stack([np.interp(t, s, points[:, 0]), np.interp(t, s, points[:, 1])], 1)


def skeleton_graph(skeleton: np.ndarray, start_xy=START_XY, spur_px: float = 10.0, step_px: float = 13.0,
                   min_component_px: int = 20, mask: np.ndarray | None = None) -> nx.DiGraph:
    """The directed tree a one-pixel skeleton draws, rooted at the pixel nearest ``start_xy``.

    Every skeleton component of at least ``min_component_px`` pixels is rooted at its pixel
    nearest the start; its branches are the shortest skeleton paths from the root to each pixel
    that ends a path (no farther neighbour), longest first; a branch adding fewer than ``spur_px``
    new pixels of length is a spur (an arrowhead wing, a blob's corner) and dropped. Edges point
    away from the root; nodes every about ``step_px`` pixels, plus the splits; node attribute
    ``pos`` = float ``[x, y]`` in pixels. Thinning shortens a line by about its half width at each
    end: given the line ``mask`` the skeleton came from, each chain's free ends are pushed on along
    their direction to the mask's edge.
    """
    graph = nx.DiGraph()
    if not skeleton.any():
        return graph
    xy, adj = _pixel_adjacency(skeleton)
    labels, n_comp = ndimage.label(skeleton, structure=np.ones((3, 3)))
    comp_of = labels[xy[:, 1].astype(int), xy[:, 0].astype(int)]
    start = np.asarray(start_xy, np.float64)
    order = sorted(range(1, n_comp + 1), key=lambda c: np.min(np.linalg.norm(xy[comp_of == c] - start, axis=1)))
    for comp in order:
        members = np.nonzero(comp_of == comp)[0]
        if len(members) < min_component_px:
            continue
        root = int(members[np.argmin(np.linalg.norm(xy[members] - start, axis=1))])
        dist, parent = _dijkstra(adj, root)
        # path ends: pixels no neighbour of which lies farther from the root
        ends = [i for i in dist if all(dist[j] <= dist[i] for j, _ in adj[i]) and i != root]
        kept: set[int] = {root}
        children: dict[int, list[int]] = {}
        for end in sorted(ends, key=lambda i: -dist[i]):
            chain = [end]
            while chain[-1] not in kept:
                chain.append(parent[chain[-1]])
            if dist[end] - dist[chain[-1]] < spur_px:
                continue
            for child, par in zip(chain[:-1], chain[1:]):
                kept.add(child)
                children.setdefault(par, []).append(child)
        _add_tree(graph, xy, root, children, step_px, mask)
    return graph


def _extend_to_mask_edge(points: np.ndarray, mask: np.ndarray | None, max_px: float = 5.0) -> np.ndarray:
    """``points`` (N, 2) with its last point moved on along the last 5 px' direction while inside ``mask``."""
    if mask is None or len(points) < 2:
        return points
    back = points[max(0, len(points) - 6)]
    d = points[-1] - back
    if not np.linalg.norm(d):
        return points
    d = d / np.linalg.norm(d)
    h, w = mask.shape
    end = points[-1]
    for t in np.arange(0.5, max_px + 1e-9, 0.5):
        x, y = np.round(points[-1] + t * d).astype(int)
        if not (0 <= x < w and 0 <= y < h and mask[y, x]):
            break
        end = points[-1] + t * d
    return np.vstack([points[:-1], end[None]])


def _add_tree(graph: nx.DiGraph, xy: np.ndarray, root: int, children: dict[int, list[int]], step_px: float,
              mask: np.ndarray | None = None) -> None:
    """Add the pixel tree ``children`` (from ``root``) to ``graph`` as resampled chains between
    splits, free ends pushed to the edge of ``mask`` (:func:`_extend_to_mask_edge`)."""
    def add_node(p) -> int:
        k = graph.number_of_nodes()
        graph.add_node(k, pos=np.asarray(p, np.float64))
        return k

    # the root's own free end: walk back from the root against its first chain's direction
    first = [root]
    while len(children.get(first[-1], [])) >= 1 and len(first) < 7:
        first.append(children[first[-1]][0])
    stack = [(root, add_node(_extend_to_mask_edge(xy[first[::-1]], mask)[-1]))]
    while stack:
        pixel, node = stack.pop()
        for child in children.get(pixel, []):
            chain = [pixel, child]
            while len(children.get(chain[-1], [])) == 1:
                chain.append(children[chain[-1]][0])
            pts = _smooth_chain(xy[chain])
            if not children.get(chain[-1]):
                pts = _extend_to_mask_edge(pts, mask)
            pts = _resample(pts, step_px)
            prev = node
            for p in pts[1:]:
                k = add_node(p)
                graph.add_edge(prev, k)
                prev = k
            if children.get(chain[-1]):
                stack.append((chain[-1], prev))


def recover_graph(rgb: np.ndarray, viz: np.ndarray, **kwargs) -> nx.DiGraph:
    """The successor graph drawn in ``viz`` over ``rgb`` (both (H, W, 3) uint8): see the module doc."""
    if rgb.shape != viz.shape:
        raise ValueError(f"rgb {rgb.shape} and viz {viz.shape} differ in shape")
    mask = overlay_mask(rgb, viz)
    return skeleton_graph(thin(mask), mask=mask, **kwargs)


def _raster(graph: nx.DiGraph, shape=(256, 256)) -> np.ndarray:
    """(H, W) bool: the graph's edges drawn one pixel wide."""
    canvas = np.zeros(shape, np.uint8)
    for u, v in graph.edges:
        a = np.round(np.asarray(graph.nodes[u]["pos"], float)).astype(int)
        b = np.round(np.asarray(graph.nodes[v]["pos"], float)).astype(int)
        cv2.line(canvas, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), 1, 1)
    return canvas.astype(bool)


def lane_pixel_scores(gt: nx.DiGraph, pred: nx.DiGraph, radii=PIXEL_RADII, shape=(256, 256)) -> dict[str, float]:
    """Lane-pixel precision and recall: both graphs drawn one pixel wide, a predicted pixel is right
    within ``r`` pixels of a GT pixel and a GT pixel found within ``r`` of a predicted one.

    Returns ``{"pix_p@8", "pix_r@8", "pix_p@16", "pix_r@16"}`` (NaN precision for an empty prediction
    counts as 0).
    """
    g, p = _raster(gt, shape), _raster(pred, shape)
    d_to_gt = ndimage.distance_transform_edt(~g) if g.any() else np.full(shape, np.inf)
    d_to_pred = ndimage.distance_transform_edt(~p) if p.any() else np.full(shape, np.inf)
    out = {}
    for r in radii:
        out[f"pix_p@{r}"] = float((d_to_gt[p] <= r).mean()) if p.any() else 0.0
        out[f"pix_r@{r}"] = float((d_to_pred[g] <= r).mean()) if g.any() else float("nan")
    return out


def score_crop(gt: nx.DiGraph, pred: nx.DiGraph) -> dict[str, float]:
    """The official successor-LGP metrics of ``pred`` against ``gt`` plus :func:`lane_pixel_scores`."""
    return {**evaluate_graph(gt, pred), **lane_pixel_scores(gt, pred)}
