"""Drawing helpers of the readable overlays: segments clipped to the canvas (bounded, never an
OpenCV error for geometry far off the image), a legend and a scale bar in metres."""

from __future__ import annotations

import math
from typing import Sequence

import cv2
import numpy as np

__all__ = ["clip_segment", "nice_length", "draw_arrows", "draw_legend", "draw_scale_bar"]

Colour = tuple[int, int, int]


def clip_segment(p: np.ndarray, q: np.ndarray, width: float, height: float):
    """The part of segment ``p -> q`` (float px) inside ``[0, width] x [0, height]`` (Liang-Barsky),
    as ``(p', q', q_inside)``; None when nothing of it is inside or a coordinate is not finite."""
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(q))):
        return None
    d = q - p
    t0, t1 = 0.0, 1.0
    for edge_p, edge_q in ((-d[0], p[0]), (d[0], width - p[0]), (-d[1], p[1]), (d[1], height - p[1])):
        if edge_p == 0:
            if edge_q < 0:
                return None
            continue
        t = edge_q / edge_p
        if edge_p < 0:
            t0 = max(t0, t)
        else:
            t1 = min(t1, t)
        if t0 > t1:
            return None
    return p + t0 * d, p + t1 * d, t1 == 1.0


def draw_arrows(canvas: np.ndarray, segments: Sequence[tuple[np.ndarray, np.ndarray]], colour: Colour,
                thickness: int, head: bool = True) -> None:
    """Segments (canvas px) as lines with an arrow head at their end (the driving direction) where
    the end is on the canvas; the parts off the canvas are clipped away."""
    h, w = canvas.shape[:2]
    for p, q in segments:
        clipped = clip_segment(np.asarray(p, dtype=np.float64), np.asarray(q, dtype=np.float64), w - 1, h - 1)
        if clipped is None:
            continue
        a, b, end_inside = clipped
        a, b = tuple(int(round(c)) for c in a), tuple(int(round(c)) for c in b)
        if head and end_inside:
            length = math.hypot(b[0] - a[0], b[1] - a[1])
            tip = min(0.4, 6.0 / length) if length > 0 else 0.3  # about 6 px heads, whatever the edge length
            cv2.arrowedLine(canvas, a, b, colour, thickness, cv2.LINE_AA, tipLength=tip)
        else:
            cv2.line(canvas, a, b, colour, thickness, cv2.LINE_AA)


def nice_length(metres: float) -> float:
    """The largest 1, 2 or 5 x 10^k not above ``metres`` (a scale bar's length)."""
    if not metres > 0:
        return 0.0
    base = 10.0 ** math.floor(math.log10(metres))
    return max(f * base for f in (1.0, 2.0, 5.0) if f * base <= metres)


def _font_scale(canvas: np.ndarray) -> float:
    return max(0.35, min(1.2, max(canvas.shape[:2]) / 1600))


def _text(canvas, text: str, org: tuple[int, int], scale: float) -> None:
    thick = max(1, round(scale * 1.5))
    cv2.putText(canvas, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), thick + 2, cv2.LINE_AA)
    cv2.putText(canvas, text, org, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thick, cv2.LINE_AA)


def draw_legend(canvas: np.ndarray, entries: Sequence[tuple[str, Colour, int]]) -> None:
    """A legend box in the top-left corner: per entry an arrow in its colour (and thickness) and
    its label."""
    scale = _font_scale(canvas)
    line = int(round(28 * scale / 0.6))
    (tw, _), _ = cv2.getTextSize(max((e[0] for e in entries), key=len), cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    sample = int(round(40 * scale / 0.6))
    x0, y0 = 8, 8
    box = canvas[y0:y0 + line * len(entries) + 8, x0:x0 + sample + tw + 24]
    box[:] = (box * 0.35).astype(np.uint8)  # a dark box behind the legend
    for i, (label, colour, thickness) in enumerate(entries):
        y = y0 + 4 + line * i + line // 2
        cv2.arrowedLine(canvas, (x0 + 6, y), (x0 + 6 + sample, y), colour, thickness, cv2.LINE_AA, tipLength=0.3)
        _text(canvas, label, (x0 + sample + 14, y + int(8 * scale / 0.6)), scale)


def draw_scale_bar(canvas: np.ndarray, metres_per_px: float) -> None:
    """A scale bar in the bottom-left corner: a round length in metres, about a fifth of the width."""
    h, w = canvas.shape[:2]
    metres = nice_length(w / 5 * metres_per_px)
    if metres <= 0:
        return
    length = int(round(metres / metres_per_px))
    scale = _font_scale(canvas)
    x0, y0 = 12, h - 14
    bar = max(3, int(round(6 * scale / 0.6)))
    cv2.rectangle(canvas, (x0 - 2, y0 - bar - 2), (x0 + length + 2, y0 + 2), (0, 0, 0), -1)
    cv2.rectangle(canvas, (x0, y0 - bar), (x0 + length, y0), (255, 255, 255), -1)
    label = f"{metres:g} m"
    _text(canvas, label, (x0, y0 - bar - 8), scale)
