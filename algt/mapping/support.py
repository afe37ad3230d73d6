"""Lane support: where the successor predictions of many start poses agree (``algt map``'s consensus seeding).

A successor model trained only on poses at a lane start predicts confident paths from every pose,
also from buildings or against the traffic, and its existence scores hardly tell those apart
(measured on the demo model, ``bench/map_seeding.py``: ROC AUC 0.43-0.71 for the max score,
the number of paths, the first segment's angle or a second pose further along). What does
separate them is agreement between poses: a real lane is predicted, in the same direction, from
many poses that see it, a hallucinated path only from its own pose (AUC 0.79 per predicted
point, same bench).

:class:`LaneSupport` counts that agreement. Each candidate pose's predicted successor graph
(image pixels) votes once for every cell of a ``cell`` px grid and direction bin (``bins`` of
``2 pi / bins`` rad) its edges pass through; a pose's ROI (the 256x256 px square ahead of it)
counts once as "seen" for every cell it covers. After :meth:`finalize`,

    support(x, y, heading) = (most votes of the heading's bin in the ``box`` x ``box`` cells
                              around the cell) / (poses that saw the cell)

is the fraction of the poses that saw a place which predicted a lane through it in that
direction (dimensionless, so it does not depend on the grid's spacing or on the image border;
the window forgives a path one cell off). A successor model predicts only the lanes reachable
from its own pose, so even on a lane most poses that see it do not vote for it: with the demo
model half of its predicted points have support <= 0.02 and one in a hundred >= 0.1.

A model that predicts lane masks (the mask head, or the method's ego-lane regressor) also gives
the **lane probability**: each candidate's context-lane mask (:meth:`add_lanes`) warped onto the
same grid and averaged over the candidates whose mask covers a cell. It has no direction, but it
says where lanes are from every pose, not only from the poses a lane starts at: on the demo
model's 768 px tile it drops a fifth of the predicted points and keeps 99.8 % of those on a GT
lane in their direction (``bench/map_seeding.py``).
"""

from __future__ import annotations

import math

import cv2
import networkx as nx
import numpy as np
from scipy.ndimage import map_coordinates, maximum_filter

from algt.graph import CONTEXT_SIZE, ROI_OFFSET, ROI_SIZE

__all__ = ["LaneSupport"]


class LaneSupport:
    """Direction-binned vote map over an image of ``width`` x ``height`` px (see the module docstring)."""

    def __init__(self, width: int, height: int, cell: float = 8.0, bins: int = 8, box: int = 3):
        if not (cell > 0 and bins >= 1 and box >= 1 and width >= 1 and height >= 1):
            raise ValueError(f"lane support needs cell > 0 px, bins >= 1, box >= 1 and a non-empty image, "
                             f"got cell={cell}, bins={bins}, box={box}, size={width}x{height}")
        self.width, self.height, self.cell, self.bins, self.box = int(width), int(height), float(cell), int(bins), int(box)
        self.shape = (int(math.ceil(height / cell)), int(math.ceil(width / cell)))
        self.votes = np.zeros((*self.shape, self.bins), dtype=np.float32)  # (rows, cols, bins)
        self.seen = np.zeros(self.shape, dtype=np.float32)
        self.poses = 0
        self.lane_sum = np.zeros(self.shape, dtype=np.float32)  # summed lane probability per cell
        self.lane_seen = np.zeros(self.shape, dtype=np.float32)  # candidates whose mask covers the cell
        self._support: np.ndarray | None = None
        self._ratio: np.ndarray | None = None
        self._lanes: np.ndarray | None = None

    # ------------------------------------------------------------------ voting
    def _bin(self, heading: np.ndarray | float) -> np.ndarray:
        return np.round(np.asarray(heading) / (2 * math.pi / self.bins)).astype(np.int64) % self.bins

    def add(self, roi_to_image: np.ndarray, graph: nx.DiGraph) -> None:
        """One candidate pose: its ROI (2x3 affine ROI px -> image px) is seen, and the edges of its
        predicted ``graph`` (node ``pos`` in image px) vote once per cell and bin."""
        if self._support is not None:
            raise RuntimeError("lane support is finalised; no more votes")
        corners = np.array([[0, 0], [ROI_SIZE, 0], [ROI_SIZE, ROI_SIZE], [0, ROI_SIZE]], dtype=np.float64)
        quad = corners @ roi_to_image[:, :2].T + roi_to_image[:, 2]
        mask = np.zeros(self.shape, dtype=np.uint8)
        cv2.fillConvexPoly(mask, np.round(quad / self.cell * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
        self.seen += mask
        cells = self._edge_cells(graph)
        if len(cells):
            self.votes[cells[:, 0], cells[:, 1], cells[:, 2]] += 1.0
        self.poses += 1

    def add_lanes(self, roi_to_image: np.ndarray, lane_prob: np.ndarray, extent: float) -> None:
        """One candidate's context-lane probability ``lane_prob`` (s, s), over the ``extent`` px square
        at the centre of its 512 px context crop (the model's view), onto the grid: each grid cell
        fully covered by the mask (bilinear, cell centres) adds its probability and counts once."""
        if self._support is not None:
            raise RuntimeError("lane support is finalised; no more lane masks")
        lane_prob = np.asarray(lane_prob, dtype=np.float32)
        if lane_prob.ndim != 2 or lane_prob.shape[0] != lane_prob.shape[1] or not extent > 0:
            raise ValueError(f"a lane mask is a square (s, s) array over a positive extent, got "
                             f"{lane_prob.shape} over {extent} px")
        size = lane_prob.shape[0]
        step = float(extent) / size  # context px per mask cell
        start = (CONTEXT_SIZE - float(extent)) / 2 - ROI_OFFSET  # the mask's left/top edge in ROI px
        mask_to_roi = np.array([[step, 0.0, start + 0.5 * step], [0.0, step, start + 0.5 * step], [0, 0, 1]])
        image_to_grid = np.array([[1 / self.cell, 0.0, -0.5], [0.0, 1 / self.cell, -0.5], [0, 0, 1]])
        mask_to_grid = image_to_grid @ np.vstack([roi_to_image, [0, 0, 1]]) @ mask_to_roi
        dsize = (self.shape[1], self.shape[0])
        warped = cv2.warpAffine(lane_prob, mask_to_grid[:2], dsize, flags=cv2.INTER_LINEAR)
        covered = cv2.warpAffine(np.ones_like(lane_prob), mask_to_grid[:2], dsize, flags=cv2.INTER_LINEAR) > 0.999
        self.lane_sum[covered] += warped[covered]
        self.lane_seen[covered] += 1.0

    def _edge_cells(self, graph: nx.DiGraph, step: float = 2.0) -> np.ndarray:
        """Unique ``(row, col, bin)`` of the cells the edges pass through (points every ``step`` px)."""
        out = []
        for u, v in graph.edges:
            p = np.asarray(graph.nodes[u]["pos"][:2], dtype=np.float64)
            q = np.asarray(graph.nodes[v]["pos"][:2], dtype=np.float64)
            length = float(np.hypot(*(q - p)))
            if not length > 0 or not np.isfinite(length):
                continue
            t = np.arange(0.0, length, step)[:, None] / length
            xy = p + t * (q - p)
            b = int(self._bin(math.atan2(q[1] - p[1], q[0] - p[0])))
            col, row = np.floor(xy[:, 0] / self.cell).astype(np.int64), np.floor(xy[:, 1] / self.cell).astype(np.int64)
            ok = (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
            out.append(np.stack([row[ok], col[ok], np.full(int(ok.sum()), b)], axis=1))
        if not out:
            return np.zeros((0, 3), dtype=np.int64)
        return np.unique(np.concatenate(out), axis=0)

    def finalize(self) -> None:
        """The most votes of a bin within the box window, divided by the cell's ``seen``."""
        seen = np.maximum(self.seen, 1.0)[..., None]
        self._ratio = (self.votes / seen).astype(np.float32)  # unfiltered: where the seeds go
        self._support = (maximum_filter(self.votes, size=(self.box, self.box, 1), mode="constant") / seen).astype(np.float32)
        if self.has_lanes:
            self._lanes = self.lane_sum.astype(np.float64) / np.maximum(self.lane_seen, 1.0)

    @property
    def has_lanes(self) -> bool:
        """Whether any candidate gave a lane mask (:meth:`add_lanes`)."""
        return bool(self.lane_seen.any())

    @property
    def finalized(self) -> bool:
        return self._support is not None

    # ------------------------------------------------------------------ queries
    def values(self, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Support at points ``xy`` (N, 2) image px with directions ``heading`` (N,) rad; 0 outside."""
        if self._support is None:
            raise RuntimeError("finalize() the lane support first")
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        col, row = np.floor(xy[:, 0] / self.cell), np.floor(xy[:, 1] / self.cell)
        ok = np.isfinite(col) & np.isfinite(row) & (row >= 0) & (row < self.shape[0]) & (col >= 0) & (col < self.shape[1])
        out = np.zeros(len(xy), dtype=np.float64)
        b = self._bin(np.asarray(heading, dtype=np.float64).reshape(-1)[ok])
        out[ok] = self._support[row[ok].astype(np.int64), col[ok].astype(np.int64), b]
        return out

    def value(self, x: float, y: float, heading: float) -> float:
        return float(self.values(np.array([[x, y]]), np.array([heading]))[0])

    def lane_values(self, xy: np.ndarray) -> np.ndarray:
        """Lane probability at points ``xy`` (N, 2) image px (bilinear between cell centres; 0 where
        no mask covered a cell, and outside the image)."""
        if self._support is None:
            raise RuntimeError("finalize() the lane support first")
        if self._lanes is None:
            raise RuntimeError("no lane masks were added (a model without a mask head or regressor)")
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        rows_cols = (xy[:, ::-1] / self.cell - 0.5).T  # cell centres at (i + 0.5) * cell px
        return map_coordinates(self._lanes, rows_cols, order=1, mode="grid-constant", cval=0.0)

    def seeds(self, min_support: float, spacing: float, margin: float = 0.0) -> list[tuple[float, float, float]]:
        """Start poses where the votes peak: every cell and bin whose own vote fraction (votes /
        seen, without the window) is >= ``min_support`` and the maximum of its 3x3 cell window in
        its bin, strongest first, at the cell centre with the bin's heading; a peak within
        ``spacing`` px of a stronger one of a bin within one of its own is dropped, as is one
        within ``margin`` px of the image border."""
        if self._support is None:
            raise RuntimeError("finalize() the lane support first")
        s = self._ratio
        local_max = s >= maximum_filter(s, size=(3, 3, 1), mode="constant", cval=-1.0)
        rows, cols, bins = np.nonzero(local_max & (s >= min_support))
        order = np.lexsort((bins, cols, rows, -s[rows, cols, bins]))  # strongest first, ties by position
        kept: list[tuple[float, float, float]] = []
        grid: dict[tuple[int, int], list[tuple[float, float, int]]] = {}  # kept peaks by cell of `spacing` px
        size = max(float(spacing), 1e-9)
        for i in order:
            x, y = (cols[i] + 0.5) * self.cell, (rows[i] + 0.5) * self.cell
            if not (margin <= x < self.width - margin and margin <= y < self.height - margin):
                continue
            b = int(bins[i])
            gx, gy = int(x // size), int(y // size)
            if any(math.hypot(x - kx, y - ky) < spacing and min((b - kb) % self.bins, (kb - b) % self.bins) <= 1
                   for dx in (-1, 0, 1) for dy in (-1, 0, 1) for kx, ky, kb in grid.get((gx + dx, gy + dy), ())):
                continue
            kept.append((float(x), float(y), 2 * math.pi * b / self.bins))
            grid.setdefault((gx, gy), []).append((x, y, b))
        return kept

    # ------------------------------------------------------------------ state
    def state(self) -> dict:
        return {"size": (self.width, self.height), "cell": self.cell, "bins": self.bins, "box": self.box,
                "votes": self.votes, "seen": self.seen, "poses": self.poses, "finalized": self.finalized,
                "lane_sum": self.lane_sum, "lane_seen": self.lane_seen}

    @classmethod
    def from_state(cls, state: dict) -> "LaneSupport":
        out = cls(*state["size"], state["cell"], state["bins"], state["box"])
        out.votes, out.seen, out.poses = state["votes"], state["seen"], int(state["poses"])
        out.lane_sum, out.lane_seen = state["lane_sum"], state["lane_seen"]
        if state["finalized"]:
            out.finalize()
        return out
