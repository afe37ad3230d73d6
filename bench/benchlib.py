"""Helpers shared by the bench scripts (``from benchlib import ...``: a script's own folder is on its path)."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np
from scipy.stats import rankdata

__all__ = ["roc_auc", "best_time", "median_time"]


def roc_auc(label, score) -> float:
    """Mann-Whitney ROC AUC of ``score`` separating ``label`` True from False (ties count half);
    NaN when either class is empty."""
    label = np.asarray(label, bool)
    ranks = rankdata(np.asarray(score, dtype=np.float64))
    n1, n0 = int(label.sum()), int((~label).sum())
    return float((ranks[label].sum() - n1 * (n1 + 1) / 2) / (n1 * n0)) if n1 and n0 else float("nan")


def median_time(fn: Callable, repeats: int, warmup: int = 1) -> float:
    """The median wall time (seconds) of ``repeats`` calls ``fn()``, after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def best_time(fn: Callable, *args, repeats: int = 1) -> float:
    """The shortest wall time (seconds) of ``repeats`` calls ``fn(*args)``."""
    best = float("inf")
    for _ in range(max(1, repeats)):
        start = time.perf_counter()
        fn(*args)
        best = min(best, time.perf_counter() - start)
    return best
