"""Dense lane evidence: every predicted lane of a mapping run accumulated by position and direction.

:class:`LaneField` is a grid of ``cell`` px cells over the image with ``bins`` direction bins
(``2 pi / bins`` rad each, image axes, y down). Each predicted edge adds its length to the cells
it passes through (bilinear between cell centres) and to the two direction bins around its
heading (linear), so after :meth:`LaneField.finalize` (a Gaussian of ``sigma`` px across the
image and of one bin across the directions) the field at a point and heading is, on a lane's
centreline, about the number of predictions that drew that lane there in that direction (the
units are "votes": a single straight prediction gives about 1 on its own line). A lane
predicted from many poses stands out as a ridge of many votes along its centreline, a
hallucinated path as a faint line of one; the ridge, not any single prediction, is where
:func:`algt.mapping.trace.trace_lane_graph` draws the lane.
"""

from __future__ import annotations

import math

import networkx as nx
import numba
import numpy as np
from scipy.ndimage import gaussian_filter, gaussian_filter1d

__all__ = ["LaneField"]


class LaneField:
    """Direction-binned lane density over a ``width`` x ``height`` px image (module docstring)."""

    def __init__(self, width: int, height: int, cell: float = 2.0, bins: int = 24, sigma: float = 2.0):
        if not (cell > 0 and bins >= 4 and sigma > 0 and width >= 1 and height >= 1):
            raise ValueError(f"a lane field needs cell > 0 px, bins >= 4, sigma > 0 px and a non-empty image, "
                             f"got cell={cell}, bins={bins}, sigma={sigma}, size={width}x{height}")
        self.width, self.height = int(width), int(height)
        self.cell, self.bins, self.sigma = float(cell), int(bins), float(sigma)
        self.shape = (int(math.ceil(height / cell)), int(math.ceil(width / cell)))
        self.votes = np.zeros((self.bins, *self.shape), dtype=np.float32)  # (bins, rows, cols)
        self.field: np.ndarray | None = None

    # ------------------------------------------------------------------ accumulation
    def add_segments(self, start: np.ndarray, end: np.ndarray, weight: np.ndarray | float = 1.0) -> None:
        """Segments ``start`` -> ``end`` ((N, 2) image px each), ``weight`` (N,) or one number each:
        their length, at points every half cell, onto the grid."""
        if self.field is not None:
            raise RuntimeError("the lane field is finalised; no more evidence")
        a = np.asarray(start, dtype=np.float64).reshape(-1, 2)
        b = np.asarray(end, dtype=np.float64).reshape(-1, 2)
        w = np.broadcast_to(np.asarray(weight, dtype=np.float64), (len(a),))
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        ok = np.isfinite(length) & (length > 0) & np.isfinite(w) & (w > 0)
        if not ok.any():
            return
        a, d, length, w = a[ok], d[ok], length[ok], w[ok]
        spacing = 0.5 * self.cell
        count = np.maximum(np.ceil(length / spacing).astype(np.int64), 1)
        seg = np.repeat(np.arange(len(a)), count)
        first = np.repeat(np.cumsum(count) - count, count)
        t = (np.arange(len(seg)) - first + 0.5) / count[seg]  # point i of n at the middle of its piece
        xy = a[seg] + t[:, None] * d[seg]
        mass = (w * length / count)[seg]  # each point carries its piece's length (px) x weight
        heading = np.arctan2(d[:, 1], d[:, 0])[seg]
        self._splat(xy, heading, mass)

    def add_graph(self, graph: nx.DiGraph, weight: float = 1.0) -> None:
        """Every edge of ``graph`` (node ``pos`` in image px), in its direction."""
        if graph.number_of_edges() == 0:
            return
        pos = graph.nodes(data="pos")
        a = np.array([pos[u][:2] for u, _ in graph.edges], dtype=np.float64)
        b = np.array([pos[v][:2] for _, v in graph.edges], dtype=np.float64)
        self.add_segments(a, b, weight)

    def _splat(self, xy: np.ndarray, heading: np.ndarray, mass: np.ndarray) -> None:
        gx, gy = xy[:, 0] / self.cell - 0.5, xy[:, 1] / self.cell - 0.5  # cell centres at integers
        fb = np.mod(heading, 2 * math.pi) / (2 * math.pi / self.bins)
        x0, y0, b0 = np.floor(gx).astype(np.int64), np.floor(gy).astype(np.int64), np.floor(fb).astype(np.int64)
        fx, fy, fbin = gx - x0, gy - y0, fb - b0
        rows, cols = self.shape
        flat = self.votes.reshape(-1)
        for db, wb in ((0, 1 - fbin), (1, fbin)):
            b = (b0 + db) % self.bins
            for dy, wy in ((0, 1 - fy), (1, fy)):
                for dx, wx in ((0, 1 - fx), (1, fx)):
                    r, c = y0 + dy, x0 + dx
                    ok = (r >= 0) & (r < rows) & (c >= 0) & (c < cols)
                    index = (b[ok] * rows + r[ok]) * cols + c[ok]
                    np.add.at(flat, index, (mass * wb * wy * wx)[ok].astype(np.float32))

    # ------------------------------------------------------------------ the field
    def finalize(self, keep: np.ndarray | None = None) -> None:
        """Smooth the votes into the field; ``keep`` (rows, cols) bool: cells where lanes may be
        (the lane mask gate), the field is 0 elsewhere."""
        sigma_cells = self.sigma / self.cell
        field = gaussian_filter1d(self.votes, 1.0, axis=0, mode="wrap", truncate=3.0)
        field = gaussian_filter(field, (0, sigma_cells, sigma_cells), mode="constant", truncate=3.0)
        # one straight vote of unit density per px: its ridge peaks at 1 / (sqrt(2 pi) sigma) per px^2
        # across, at 1 / (sqrt(2 pi) x 1 bin) across the bins, and holds cell^2 px^2 per cell
        field *= (math.sqrt(2 * math.pi) * self.sigma) * math.sqrt(2 * math.pi) / self.cell ** 2
        if keep is not None:
            field *= np.asarray(keep, dtype=bool)[None]
        self.field = field.astype(np.float32)

    @property
    def finalized(self) -> bool:
        return self.field is not None

    def strength(self, xy: np.ndarray, heading: np.ndarray | float) -> np.ndarray:
        """Field at points ``xy`` (N, 2) image px and lane directions ``heading`` (N,) rad
        (trilinear; 0 outside the image)."""
        if self.field is None:
            raise RuntimeError("finalize() the lane field first")
        xy = np.ascontiguousarray(np.asarray(xy, dtype=np.float64).reshape(-1, 2))
        heading = np.ascontiguousarray(np.broadcast_to(np.asarray(heading, dtype=np.float64), (len(xy),)))
        return _sample(self.field, xy, heading, self.cell)

    def ridge(self, x: float, y: float, heading: float, search: float) -> tuple[float, float]:
        """The point across the lane from ``(x, y)`` (normal to ``heading``, within ``search`` px,
        1 px samples and a parabola through the best three) where the field peaks."""
        if self.field is None:
            raise RuntimeError("finalize() the lane field first")
        return _ridge(self.field, self.cell, float(x), float(y), float(heading), int(math.ceil(search)))

    def direction(self, x: float, y: float, heading: float, spread: int = 2) -> float:
        """:meth:`heading_at` of one point."""
        if self.field is None:
            raise RuntimeError("finalize() the lane field first")
        return _direction(self.field, self.cell, float(x), float(y), float(heading), int(spread))

    def heading_at(self, xy: np.ndarray, heading: np.ndarray, spread: int = 2) -> np.ndarray:
        """The field's own direction near ``heading`` at ``xy`` (N, 2): the mean of the bin
        directions within ``spread`` bins, weighted by the field there (``heading`` where it is 0)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        heading = np.broadcast_to(np.asarray(heading, dtype=np.float64), (len(xy),))
        width = 2 * math.pi / self.bins
        centre = np.round(heading / width)
        sx, sy = np.zeros(len(xy)), np.zeros(len(xy))
        for k in range(-spread, spread + 1):
            angle = (centre + k) * width
            v = self.strength(xy, angle)
            sx += v * np.cos(angle)
            sy += v * np.sin(angle)
        return np.where(np.hypot(sx, sy) > 0, np.arctan2(sy, sx), heading)

    def peaks(self, min_strength: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cells whose strongest bin reaches ``min_strength``: ``(xy (M, 2) px at cell centres,
        heading (M,) rad of that bin, strength (M,))``, strongest first (ties by position)."""
        if self.field is None:
            raise RuntimeError("finalize() the lane field first")
        best = self.field.max(axis=0)
        rows, cols = np.nonzero(best >= min_strength)
        b = self.field[:, rows, cols].argmax(axis=0)
        s = best[rows, cols]
        order = np.lexsort((cols, rows, -s))
        xy = np.stack([(cols[order] + 0.5) * self.cell, (rows[order] + 0.5) * self.cell], axis=1)
        return xy, b[order] * (2 * math.pi / self.bins), s[order].astype(np.float64)


@numba.njit(cache=True, nogil=True)
def _sample(field, xy, heading, cell):  # pragma: no cover - compiled
    """Trilinear samples of ``field`` (bins, rows, cols) at ``xy`` (N, 2) px, ``heading`` (N,) rad."""
    bins, rows, cols = field.shape
    width = 2 * math.pi / bins
    out = np.zeros(len(xy))
    for i in range(len(xy)):
        gx, gy = xy[i, 0] / cell - 0.5, xy[i, 1] / cell - 0.5
        h = heading[i]
        if not (np.isfinite(gx) and np.isfinite(gy) and np.isfinite(h)):
            continue
        fb = (h % (2 * math.pi)) / width
        x0, y0, b0 = int(math.floor(gx)), int(math.floor(gy)), int(math.floor(fb))
        fx, fy, fbin = gx - x0, gy - y0, fb - b0
        total = 0.0
        for db in range(2):
            wb = fbin if db else 1.0 - fbin
            b = (b0 + db) % bins
            for dy in range(2):
                wy = fy if dy else 1.0 - fy
                r = y0 + dy
                if r < 0 or r >= rows:
                    continue
                for dx in range(2):
                    c = x0 + dx
                    if c < 0 or c >= cols:
                        continue
                    wx = fx if dx else 1.0 - fx
                    total += wb * wy * wx * field[b, r, c]
        out[i] = total
    return out


@numba.njit(cache=True, nogil=True)
def _sample_one(field, cell, x, y, h):  # pragma: no cover - compiled
    xy = np.empty((1, 2))
    xy[0, 0], xy[0, 1] = x, y
    hh = np.empty(1)
    hh[0] = h
    return _sample(field, xy, hh, cell)[0]


@numba.njit(cache=True, nogil=True)
def _ridge(field, cell, x, y, heading, search):  # pragma: no cover - compiled
    nx_, ny_ = -math.sin(heading), math.cos(heading)
    n = 2 * search + 1
    xy = np.empty((n, 2))
    hh = np.full(n, heading)
    for i in range(n):
        t = i - search
        xy[i, 0], xy[i, 1] = x + t * nx_, y + t * ny_
    s = _sample(field, xy, hh, cell)
    best = 0
    for i in range(1, n):
        if s[i] > s[best]:
            best = i
    offset = float(best - search)
    if 0 < best < n - 1:
        denom = s[best - 1] - 2 * s[best] + s[best + 1]
        if denom < 0:
            offset += 0.5 * (s[best - 1] - s[best + 1]) / denom
    return x + offset * nx_, y + offset * ny_


@numba.njit(cache=True, nogil=True)
def _direction(field, cell, x, y, heading, spread):  # pragma: no cover - compiled
    bins = field.shape[0]
    width = 2 * math.pi / bins
    centre = round(heading / width)
    sx = sy = 0.0
    for k in range(-spread, spread + 1):
        angle = (centre + k) * width
        v = _sample_one(field, cell, x, y, angle)
        sx += v * math.cos(angle)
        sy += v * math.sin(angle)
    if sx == 0.0 and sy == 0.0:
        return heading
    return math.atan2(sy, sx)
