"""Path representations: uniformly resampled polylines and least-squares Bézier curves.

All point arrays are ``(..., L, 2)`` of ``[x, y]``; pixels unless a function says normalised.
Normalised coordinates map the 256x256 ROI to [0, 1]: ``u = x / 256``, ``v = y / 256``.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
from scipy.special import comb

from algt.graph import REPRESENTATIONS, ROI_SIZE

__all__ = [
    "REPRESENTATIONS",
    "DEFAULT_N",
    "arc_length",
    "resample_polyline",
    "bernstein_matrix",
    "fit_bezier",
    "evaluate_bezier",
    "encode_path",
    "decode_path",
    "num_control_points",
    "to_normalised",
    "to_pixels",
]

# n of a representation when none is given: polyline points / Bézier degree (the method's sizes;
# algt.graph.representation.Representation is the object that carries a representation and its n)
DEFAULT_N = {"polyline": 20, "bezier": 10}


def arc_length(points: np.ndarray) -> np.ndarray:
    """Cumulative arc length (L,) along points (L, 2), starting at 0."""
    points = np.asarray(points, dtype=np.float64)
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def resample_polyline(points: np.ndarray, n: int = 20) -> np.ndarray:
    """Resample a polyline (L, 2) to ``n`` points equally spaced by arc length, endpoints kept.

    A path of one point (or of zero length) gives ``n`` copies of its first point.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if n < 2:
        raise ValueError(f"resample_polyline needs n >= 2, got {n}")
    if len(points) == 0:
        raise ValueError("resample_polyline got an empty path")
    s = arc_length(points)
    if s[-1] <= 0:
        return np.repeat(points[:1], n, axis=0)
    keep = np.concatenate([[True], np.diff(s) > 0])  # drop repeated points: np.interp needs increasing s
    s, points = s[keep], points[keep]
    targets = np.linspace(0.0, s[-1], n)
    return np.stack([np.interp(targets, s, points[:, 0]), np.interp(targets, s, points[:, 1])], axis=1)


@lru_cache(maxsize=64)
def _bernstein_cached(degree: int, m: int) -> np.ndarray:
    return bernstein_matrix(degree, np.linspace(0.0, 1.0, m))


def bernstein_matrix(degree: int, t: np.ndarray) -> np.ndarray:
    """Bernstein basis ``B[i, k] = C(d, k) t_i^k (1 - t_i)^(d - k)``: shape (len(t), degree + 1)."""
    t = np.asarray(t, dtype=np.float64)[:, None]
    k = np.arange(degree + 1)[None, :]
    return comb(degree, k) * t**k * (1.0 - t) ** (degree - k)


def fit_bezier(points: np.ndarray, degree: int = 10) -> np.ndarray:
    """Least-squares Bézier fit with chord-length parametrisation; returns (degree + 1, 2).

    The first and last control points are fixed to the path's endpoints (the curve starts at the
    ego and ends at the leaf); the inner ones minimise the squared distance at the chord-length
    parameters. Short paths are densified linearly first, which keeps their shape and their chord
    parameters, so that the system is never under-determined.
    """
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if degree < 1:
        raise ValueError(f"Bezier degree must be >= 1, got {degree}")
    s = arc_length(points)
    if s[-1] <= 0:
        return np.repeat(points[:1], degree + 1, axis=0)
    if len(points) < 2 * (degree + 1):
        points = resample_polyline(points, 2 * (degree + 1))
        s = arc_length(points)
    t = s / s[-1]
    basis = bernstein_matrix(degree, t)
    control = np.empty((degree + 1, 2))
    control[0], control[-1] = points[0], points[-1]
    if degree >= 2:
        rhs = points - basis[:, :1] * points[0] - basis[:, -1:] * points[-1]
        control[1:-1] = np.linalg.lstsq(basis[:, 1:-1], rhs, rcond=None)[0]
    return control


def evaluate_bezier(control: np.ndarray, m: int = 20) -> np.ndarray:
    """Points of the Bézier curve(s) at ``m`` parameters equally spaced in [0, 1].

    ``control``: (..., degree + 1, 2) -> (..., m, 2).
    """
    control = np.asarray(control, dtype=np.float64)
    basis = _bernstein_cached(control.shape[-2] - 1, m)
    return np.einsum("mk,...kc->...mc", basis, control)


def num_control_points(representation: str, n: int) -> int:
    """Number of 2D points the model regresses: ``n`` for a polyline, ``n + 1`` for a degree-n Bézier."""
    if representation == "polyline":
        return n
    if representation == "bezier":
        return n + 1
    raise ValueError(f"unknown representation {representation!r}; choose one of {REPRESENTATIONS}")


def encode_path(points: np.ndarray, representation: str = "polyline", n: int | None = None) -> np.ndarray:
    """Path (L, 2) -> its representation: n polyline points (default 20) or n+1 Bézier control points (default degree 10)."""
    if representation == "polyline":
        return resample_polyline(points, DEFAULT_N[representation] if n is None else n)
    if representation == "bezier":
        return fit_bezier(points, DEFAULT_N[representation] if n is None else n)
    raise ValueError(f"unknown representation {representation!r}; choose one of {REPRESENTATIONS}")


def decode_path(params: np.ndarray, representation: str = "polyline", m: int = 20) -> np.ndarray:
    """Representation -> points along the path: polyline points as they are, a Bézier sampled at ``m`` points."""
    params = np.asarray(params, dtype=np.float64)
    if representation == "polyline":
        return params
    if representation == "bezier":
        return evaluate_bezier(params, m)
    raise ValueError(f"unknown representation {representation!r}; choose one of {REPRESENTATIONS}")


def to_normalised(points_px: np.ndarray, roi_size: int = ROI_SIZE) -> np.ndarray:
    """Pixels of the ROI -> normalised [0, 1] coordinates (x / roi_size, y / roi_size)."""
    return np.asarray(points_px, dtype=np.float64) / float(roi_size)


def to_pixels(points_norm: np.ndarray, roi_size: int = ROI_SIZE) -> np.ndarray:
    """Normalised [0, 1] ROI coordinates -> pixels."""
    return np.asarray(points_norm, dtype=np.float64) * float(roi_size)
