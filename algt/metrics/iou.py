"""Graph IoU: overlap of the two graphs drawn as thick lines, as the official evaluator does it.

Each graph is drawn on its own ``area_size`` uint8 canvas with OpenCV: every edge a line between
the int-truncated endpoint pixels, ``lane_width`` pixels thick, OpenCV's default line type (round
caps, clipped at the canvas border). Isolated nodes draw nothing; a self-loop draws a dot.
"""

from __future__ import annotations

import cv2
import numpy as np

from ._arrays import GraphArrays

__all__ = ["render_graph", "graph_iou"]


def render_graph(graph: GraphArrays, area_size=(256, 256), lane_width: int = 10) -> np.ndarray:
    """Binary mask ``area_size`` (rows, cols) with the graph's edges drawn (255 = lane)."""
    canvas = np.zeros(tuple(int(s) for s in area_size), dtype=np.uint8)
    if graph.num_edges == 0:
        return canvas
    # int() of a float truncates toward zero, like np.trunc.
    pix = np.trunc(graph.pos).astype(np.int64)
    if np.abs(pix).max() < 2**31:
        # one call for all edges: each 2-point open polyline is drawn exactly as cv2.line
        cv2.polylines(canvas, list(pix.astype(np.int32)[graph.edges]), False, 255, int(lane_width))
        return canvas
    for u, v in graph.edges.tolist():
        cv2.line(canvas, (int(pix[u, 0]), int(pix[u, 1])), (int(pix[v, 0]), int(pix[v, 1])),
                 255, int(lane_width))
    return canvas


def graph_iou(gt: GraphArrays, pred: GraphArrays, area_size=(256, 256), lane_width: int = 10) -> float:
    """|A and B| / (1e-8 + |A or B|) of the two rendered masks."""
    mask_gt = render_graph(gt, area_size, lane_width) > 0
    mask_pred = render_graph(pred, area_size, lane_width) > 0
    intersection = np.count_nonzero(mask_gt & mask_pred)
    union = np.count_nonzero(mask_gt | mask_pred)
    return float(intersection / (1e-8 + union))
