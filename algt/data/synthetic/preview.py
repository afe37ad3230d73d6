"""Contact sheet: ROI crops with their successor graphs drawn on top."""

from __future__ import annotations

from typing import Sequence

import cv2
import numpy as np

from algt.data.sample import Sample


def draw_graph(rgb: np.ndarray, graph) -> np.ndarray:
    """Copy of an ROI (256, 256, 3) uint8 with edges (green) and nodes (split nodes red)."""
    out = rgb.copy()
    pos = {n: tuple(int(round(v * 16)) for v in p[:2]) for n, p in graph.nodes(data="pos")}
    for u, v in graph.edges:
        cv2.line(out, pos[u], pos[v], (40, 255, 140), 1, cv2.LINE_AA, 4)
    for n, p in pos.items():
        colour = (255, 60, 60) if graph.out_degree(n) >= 2 else (40, 255, 140)
        cv2.circle(out, p, 2 * 16, colour, -1, cv2.LINE_AA, 4)
    return out


def contact_sheet(samples: Sequence[Sample], columns: int = 4, overlay: bool = True) -> np.ndarray:
    """Grid (rows*256, columns*256, 3) uint8 of the samples' ROIs, graphs overlaid."""
    if not samples:
        raise ValueError("contact sheet needs at least one sample")
    tiles = [draw_graph(s.rgb, s.graph) if overlay else s.rgb.copy() for s in samples]
    rows = -(-len(tiles) // columns)
    tiles += [np.zeros_like(tiles[0])] * (rows * columns - len(tiles))
    return np.vstack([np.hstack(tiles[r * columns:(r + 1) * columns]) for r in range(rows)])
