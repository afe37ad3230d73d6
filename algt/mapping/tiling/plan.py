"""The tile plan of a big image: cores that partition it, windows that overlap.

All coordinates are model pixels (0.15 m/px), boxes ``(x0, y0, x1, y1)`` half-open. The image is
cut into a grid of *cores* of about ``tile_size`` px that partition it exactly; each tile is
mapped on its *window*, the core grown by ``overlap`` px on every side (clipped to the image), so
every lane of a core is mapped with at least ``overlap`` px of context around it. A node of the
stitched graph belongs to the tile whose core holds its position (:meth:`TilePlan.owner`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from algt.graph import CONTEXT_SIZE

__all__ = ["Tile", "TilePlan", "plan_tiles", "DEFAULT_TILE_SIZE", "DEFAULT_OVERLAP"]

DEFAULT_TILE_SIZE = 2048  # px of a core (307 m)
DEFAULT_OVERLAP = CONTEXT_SIZE // 2  # 256 px: a pose at the core border sees its whole context inside the window
MIN_TILE_SIZE = 256

Box = tuple[int, int, int, int]


@dataclass(frozen=True)
class Tile:
    """One tile: ``index`` in the plan (row-major), grid ``col``/``row``, its ``core`` and ``window``."""

    index: int
    col: int
    row: int
    core: Box
    window: Box

    @property
    def window_size(self) -> tuple[int, int]:
        """``(width, height)`` of the window in px."""
        return self.window[2] - self.window[0], self.window[3] - self.window[1]


@dataclass(frozen=True)
class TilePlan:
    """The tiles of a ``width`` x ``height`` px image; ``xs``/``ys`` are the core borders
    (``xs[0] = 0``, ``xs[-1] = width``)."""

    width: int
    height: int
    tile_size: int
    overlap: int
    xs: tuple[int, ...]
    ys: tuple[int, ...]

    @cached_property
    def tiles(self) -> list[Tile]:
        out = []
        for row, (y0, y1) in enumerate(zip(self.ys[:-1], self.ys[1:])):
            for col, (x0, x1) in enumerate(zip(self.xs[:-1], self.xs[1:])):
                window = (max(x0 - self.overlap, 0), max(y0 - self.overlap, 0),
                          min(x1 + self.overlap, self.width), min(y1 + self.overlap, self.height))
                out.append(Tile(len(out), col, row, (x0, y0, x1, y1), window))
        return out

    @property
    def grid(self) -> tuple[int, int]:
        """``(columns, rows)``."""
        return len(self.xs) - 1, len(self.ys) - 1

    def owner(self, xy: np.ndarray) -> np.ndarray:
        """The index of the tile whose core holds each point ``(N, 2)`` (px; points outside the
        image go to the nearest border tile)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        cols, rows = self.grid
        col = np.clip(np.searchsorted(self.xs, xy[:, 0], side="right") - 1, 0, cols - 1)
        row = np.clip(np.searchsorted(self.ys, xy[:, 1], side="right") - 1, 0, rows - 1)
        return row * cols + col


def _borders(length: int, tile_size: int) -> tuple[int, ...]:
    n = max(1, math.ceil(length / tile_size))
    return tuple(int(round(v)) for v in np.linspace(0, length, n + 1))


def plan_tiles(width: int, height: int, tile_size: int = DEFAULT_TILE_SIZE,
               overlap: int = DEFAULT_OVERLAP) -> TilePlan:
    """Cores of at most ``tile_size`` px (equal sizes, ``ceil(side / tile_size)`` per side) and
    windows ``overlap`` px larger on each side."""
    if width < 1 or height < 1:
        raise ValueError(f"image size must be positive, got {width} x {height} px")
    if tile_size < MIN_TILE_SIZE:
        raise ValueError(f"--tile-size must be >= {MIN_TILE_SIZE} px, got {tile_size}")
    if overlap < 0:
        raise ValueError(f"tile overlap must be >= 0 px, got {overlap}")
    return TilePlan(width, height, tile_size, overlap, _borders(width, tile_size), _borders(height, tile_size))
