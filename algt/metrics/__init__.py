"""The UrbanLaneGraph successor-LGP metrics, exact and fast.

* :func:`evaluate_graph` scores one (GT, prediction) pair, bit for bit like the official evaluator
  (``urbanlanegraph_evaluator`` 0.11), quirks included; one module per metric:
  :mod:`.geo_topo`, :mod:`.apls`, :mod:`.sda`, :mod:`.iou`.
* :func:`evaluate_submission` scores a whole submission against the annotations and pools the
  result like the benchmark (:mod:`.pooling`).
"""

from ._arrays import GraphArrays, graph_arrays
from .core import METRIC_LABELS, METRIC_NAMES, degenerate_reason, evaluate_arrays, evaluate_graph
from .pooling import nan_counts, pool_cities, pool_samples
from .evaluate import SubmissionResult, evaluate_submission

__all__ = [
    "METRIC_NAMES",
    "METRIC_LABELS",
    "GraphArrays",
    "graph_arrays",
    "evaluate_graph",
    "evaluate_arrays",
    "degenerate_reason",
    "pool_samples",
    "pool_cities",
    "nan_counts",
    "evaluate_submission",
    "SubmissionResult",
]
