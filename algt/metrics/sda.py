"""Split detection accuracy (SDA@R), as the UrbanLaneGraph evaluator computes it.

A split is a node with out-degree >= 2 (a self-loop counts as an out-edge; merges are ignored).
GT and predicted splits are paired by a minimum-total-distance assignment; a pair is a true
positive when its Euclidean distance (pixels) is strictly below the radius ``R``.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment

from ._arrays import GraphArrays

__all__ = ["split_positions", "split_detection_accuracy"]


def split_positions(graph: GraphArrays) -> np.ndarray:
    """``(S, 2)`` positions (pixels) of the nodes with out-degree >= 2, in node order."""
    out_degree = np.bincount(graph.edges[:, 0], minlength=graph.num_nodes) if graph.num_edges else \
        np.zeros(graph.num_nodes, dtype=np.int64)
    return graph.pos[out_degree >= 2]


def split_detection_accuracy(gt: GraphArrays, pred: GraphArrays, radius: float) -> float:
    """SDA = TP / (TP + FP + FN) for the split radius ``radius`` in pixels.

    NaN when the GT has no split; 0 when the GT has splits and the prediction none.
    """
    splits_gt = split_positions(gt)
    splits_pred = split_positions(pred)
    if len(splits_gt) == 0:
        return float("nan")
    if len(splits_pred) == 0:
        return 0.0
    cost = np.linalg.norm(splits_gt[:, None, :] - splits_pred[None, :, :], axis=-1)
    rows, cols = linear_sum_assignment(cost)
    tp = int(np.sum(cost[rows, cols] < radius))
    fp = len(splits_pred) - tp
    fn = len(splits_gt) - tp
    return tp / (tp + fp + fn)
