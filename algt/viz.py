"""Figures like the method's: raw path proposals (opacity = score), the aggregated graph, the GT.

Every panel shows the 512x512 context crop with the region outside the central 256x256 ROI
darkened; graphs and proposals are given in ROI pixels and drawn shifted by the ROI offset (128).
"""

from __future__ import annotations

import os
from typing import Sequence

import networkx as nx
import numpy as np

from algt.fileio import save_figure
from algt.graph import CONTEXT_SIZE, ROI_OFFSET, ROI_SIZE

__all__ = ["darken_context", "draw_graph", "draw_scale_bar", "render_prediction"]

MODEL_GSD = 0.15  # metres per pixel of the crops


def darken_context(rgb_context: np.ndarray, factor: float = 0.45) -> np.ndarray:
    """(512, 512, 3) uint8 -> a copy with everything outside the ROI scaled by ``factor``."""
    out = rgb_context.astype(np.float32) * factor
    o = ROI_OFFSET
    out[o:o + ROI_SIZE, o:o + ROI_SIZE] = rgb_context[o:o + ROI_SIZE, o:o + ROI_SIZE]
    return out.clip(0, 255).astype(np.uint8)


def draw_graph(ax, graph: nx.DiGraph, colour: str) -> None:
    """Edges (arrows) and nodes of a graph in ROI pixels, on axes showing the 512 context."""
    o = ROI_OFFSET
    for u, v in graph.edges:
        if u == v:
            continue
        p, q = np.asarray(graph.nodes[u]["pos"])[:2] + o, np.asarray(graph.nodes[v]["pos"])[:2] + o
        ax.annotate("", xy=q, xytext=p, arrowprops=dict(arrowstyle="-|>", color=colour, lw=1.5, mutation_scale=8))
    if graph.number_of_nodes():
        xy = np.array([np.asarray(graph.nodes[n]["pos"])[:2] for n in graph.nodes]) + o
        ax.scatter(xy[:, 0], xy[:, 1], s=8, c=colour, zorder=3)


def draw_scale_bar(ax, metres_per_px: float = MODEL_GSD) -> None:
    """A scale bar (a round length in metres, about a fifth of the view) in the axes' bottom left."""
    from algt.mapping.overlay import nice_length

    x0, x1 = sorted(ax.get_xlim())
    y_bottom = max(ax.get_ylim())
    metres = nice_length((x1 - x0) / 5 * metres_per_px)
    length = metres / metres_per_px
    x, y = x0 + 0.04 * (x1 - x0), y_bottom - 0.05 * (x1 - x0)
    ax.plot([x, x + length], [y, y], color="white", lw=3, solid_capstyle="butt")
    ax.text(x + length / 2, y - 0.02 * (x1 - x0), f"{metres:g} m", color="white", ha="center", va="bottom",
            fontsize=8)


def _legend_handles(with_gt: bool) -> list:
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], color="orange", lw=2, label="path proposals (opacity = score)"),
               Line2D([], [], color="deepskyblue", lw=1.5, marker=">", markersize=5,
                      label="predicted graph (arrow: driving direction)"),
               Line2D([], [], color="red", marker="^", ls="", label="ego pose (facing up)")]
    if with_gt:
        handles.append(Line2D([], [], color="lime", lw=1.5, marker=">", markersize=5, label="ground truth"))
    return handles


def render_prediction(path: str | os.PathLike, rgb_context: np.ndarray, proposals: Sequence[np.ndarray],
                      scores: Sequence[float], graph: nx.DiGraph, gt: nx.DiGraph | None = None,
                      title: str = "") -> None:
    """Write a PNG: proposals (each (L, 2) ROI px, opacity = score), the aggregated graph, the GT,
    with a legend and a scale bar in metres (0.15 m/px)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    image = darken_context(np.asarray(rgb_context))
    panels = 3 if gt is not None else 2
    fig, axes = plt.subplots(1, panels, figsize=(4.2 * panels, 4.8), dpi=100)
    for ax, name in zip(axes, ("proposals", "aggregated graph", "ground truth")):
        ax.imshow(image)
        ax.set_title(name, fontsize=10)
        ax.set_axis_off()
    for pts, score in zip(proposals, scores):
        pts = np.asarray(pts, dtype=np.float64).reshape(-1, 2) + ROI_OFFSET
        axes[0].plot(pts[:, 0], pts[:, 1], "-", color="orange", lw=2, alpha=float(np.clip(score, 0, 1)))
    draw_graph(axes[1], graph, "deepskyblue")
    if gt is not None:
        draw_graph(axes[2], gt, "lime")
    ego = np.array([ROI_SIZE / 2, ROI_SIZE - 1.0]) + ROI_OFFSET
    for ax in axes:
        ax.plot(*ego, marker="^", color="red", markersize=7)
        ax.set_xlim(0, CONTEXT_SIZE)
        ax.set_ylim(CONTEXT_SIZE, 0)
        draw_scale_bar(ax)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.legend(handles=_legend_handles(gt is not None), loc="lower center", ncol=4, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.07, 1, 1))
    save_figure(fig, path)
    plt.close(fig)
