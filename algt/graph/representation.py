"""A path representation: which curve, its size, and the encoding between a path and control points.

``Representation("polyline", 20)``: a path as 20 points equally spaced by arc length;
``Representation("bezier", 10)``: a path as the 11 control points of its least-squares Bézier
curve of degree 10. ``n`` is the config key ``model.points`` (and ``algt oracle --points``): the
number of polyline points, or the Bézier *degree*; ``num_control_points`` is what the model
regresses (``n``, or ``n + 1``). ``n=None`` takes the representation's default
(:data:`algt.graph.curves.DEFAULT_N`: 20 points, degree 10).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from algt.graph.curves import DEFAULT_N, REPRESENTATIONS, decode_path, encode_path, num_control_points

__all__ = ["Representation"]


@dataclass(frozen=True)
class Representation:
    name: str = "polyline"
    n: int | None = None

    def __post_init__(self):
        if self.name not in REPRESENTATIONS:
            raise ValueError(f"unknown representation {self.name!r}; choose one of {REPRESENTATIONS}")
        if self.n is None:
            object.__setattr__(self, "n", DEFAULT_N[self.name])

    @classmethod
    def from_config(cls, model_cfg) -> "Representation":
        """The representation of a ``model:`` config section (``representation``, ``points``)."""
        return cls(model_cfg.get("representation", "polyline"), model_cfg.get("points"))

    @property
    def num_control_points(self) -> int:
        """2D points per path the model regresses: ``n`` (polyline) or ``n + 1`` (Bézier)."""
        return num_control_points(self.name, self.n)

    def encode(self, path: np.ndarray) -> np.ndarray:
        """A path (L, 2) -> its control points (num_control_points, 2), same units."""
        return encode_path(path, self.name, self.n)

    def decode(self, params: np.ndarray, samples: int = 20) -> np.ndarray:
        """Control points (..., num_control_points, 2) -> points along the path: a polyline's own
        points, a Bézier curve sampled at ``samples`` points (..., samples, 2)."""
        return decode_path(params, self.name, samples)

    def __str__(self) -> str:
        return f"{self.name}-{self.n}"
