"""Driving a successor-graph predictor over a whole aerial image: the ``algt map`` pipeline.

Poses are ``(x, y, heading)`` in image pixels (0.15 m/px) and radians (image axes, y down). For
each pose, the 512x512 context crop rotated so that the pose faces up (exactly as the samples
are cut, :func:`algt.data.extract.ego_affine`) goes to the driver, which returns a successor
graph in ROI pixels; the graph is mapped back to image pixels and merged into one
:class:`~algt.mapping.graph.GlobalGraph` (nodes within the merge radius fused, positions
averaged, edges directed). Every new leaf of the merged graph that lies inside the image and is
not near a pose already driven becomes a new pose, driven next (lanes are followed depth first).

Seeding rule (the demo model has no ego-lane regressor): a grid of start poses every
``seed_spacing`` px inside the image margin, ``seed_headings`` headings each (0, 45, 90, ...
degrees). A pose whose crop shows no lane gives the model's best guess; the oracle driver gives
nothing there.

The run stops when no pose is left or ``max_poses`` poses were driven. The whole state (driven
poses, queue, graph) is written to ``state_path`` after every ``checkpoint_every`` batches, so a
killed run resumes where its last checkpoint was.
"""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Protocol, Sequence

import cv2
import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from algt.data.extract import (
    SUCCESSOR_RADIUS_PX,
    array_reader,
    crop_to_roi,
    ego_affine,
    graph_to_frame,
    reach_distances,
    warp_window,
)
from algt.graph import ROI_OFFSET
from algt.fileio import atomic_write
from algt.graph.io import safe_load_pickle
from algt.mapping.graph import GlobalGraph

__all__ = ["MapConfig", "Driver", "ModelDriver", "OracleDriver", "MapRun", "seed_poses"]

Pose = tuple[float, float, float]
STATE_VERSION = 1


@dataclass
class MapConfig:
    """Settings of one mapping run (pixels at 0.15 m/px, radians)."""

    seed_spacing: int = 96
    seed_headings: int = 8
    merge_radius: float = 6.0
    max_poses: int = 20000
    batch_size: int = 16
    margin: int = 8  # poses closer than this to the image border are not driven
    revisit_radius: float = 20.0  # a pose this close to a driven one ...
    revisit_angle: float = 0.6  # ... with a heading this close is not driven again
    covered_radius: float = 16.0  # a pose on a lane mapped already (a node this close with an
    #                               outgoing edge within revisit_angle) is not driven
    checkpoint_every: int = 4  # batches between state checkpoints


class Driver(Protocol):
    """Successor graphs (ROI pixels) for a batch of context crops and their poses."""

    def predict(self, contexts: np.ndarray, poses: Sequence[Pose]) -> list[nx.DiGraph]: ...


class ModelDriver:
    """A trained ALGT model: the aggregated successor graph of each crop (batched inference)."""

    def __init__(self, model, postprocess: Callable, device):
        self.model, self.postprocess, self.device = model, postprocess, device

    def predict(self, contexts: np.ndarray, poses: Sequence[Pose]) -> list[nx.DiGraph]:
        import torch

        from algt.engine import predict_batch

        images = torch.from_numpy(np.ascontiguousarray(contexts)).permute(0, 3, 1, 2).float().div(255.0)
        with torch.no_grad():
            out = predict_batch(self.model, self.postprocess, images.to(self.device))
        return [p["graph"] for p in out]


class OracleDriver:
    """The driving oracle: the GT successor graph at each pose instead of a prediction.

    The pose snaps to the nearest GT node within ``snap_radius`` px (default: half the diagonal of
    the default seed grid, so every lane is in reach of a seed) whose heading differs by less
    than ``max_angle``; its successor tree within 300 px, cropped to the ROI, is the answer (the
    same target the samples carry). Gives the aggregation's upper bound.
    """

    def __init__(self, gt: nx.DiGraph, snap_radius: float = 68.0, max_angle: float = math.pi / 3):
        self.gt = gt
        self.nodes = [n for n in gt.nodes if gt.out_degree(n) > 0]
        if not self.nodes:
            raise ValueError("the oracle's GT graph has no edges")
        xy = np.array([gt.nodes[n]["pos"][:2] for n in self.nodes], dtype=np.float64)
        heading = []
        for n in self.nodes:
            s = next(iter(gt.successors(n)))
            d = np.asarray(gt.nodes[s]["pos"][:2], dtype=np.float64) - np.asarray(gt.nodes[n]["pos"][:2])
            heading.append(math.atan2(float(d[1]), float(d[0])))
        self.heading = np.array(heading)
        self.tree = cKDTree(xy)
        self.snap_radius, self.max_angle = snap_radius, max_angle

    def predict(self, contexts: np.ndarray, poses: Sequence[Pose]) -> list[nx.DiGraph]:
        out = []
        for x, y, h in poses:
            dist, idx = self.tree.query([x, y], k=16, distance_upper_bound=self.snap_radius)
            start = None
            for d, i in zip(np.atleast_1d(dist), np.atleast_1d(idx)):
                if np.isfinite(d) and abs(_wrap(self.heading[i] - h)) < self.max_angle:
                    start = self.nodes[i]
                    break
            if start is None:
                out.append(nx.DiGraph())
                continue
            tree = list(reach_distances(self.gt, start, SUCCESSOR_RADIUS_PX))
            roi = crop_to_roi(graph_to_frame(self.gt.subgraph(tree), _roi_affine((x, y, h))))
            out.append(roi)
        return out


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _roi_affine(pose: Pose) -> np.ndarray:
    """2x3 affine image px -> ROI px of the crop at ``pose``."""
    m = ego_affine(*pose)
    m[:, 2] -= ROI_OFFSET
    return m


def seed_poses(width: int, height: int, spacing: int, headings: int, margin: int) -> list[Pose]:
    """The seeding rule: a grid every ``spacing`` px (centred), ``headings`` directions each."""
    if spacing < 1 or headings < 1:
        raise ValueError("seed spacing and headings must be >= 1")
    xs = np.arange(margin + spacing / 2, width - margin, spacing)
    ys = np.arange(margin + spacing / 2, height - margin, spacing)
    return [(float(x), float(y), 2 * math.pi * k / headings) for y in ys for x in xs for k in range(headings)]


@dataclass
class MapRun:
    """A resumable mapping run over one image (see the module docstring)."""

    image: np.ndarray  # (H, W, 3) uint8 RGB at 0.15 m/px
    driver: Driver
    config: MapConfig = field(default_factory=MapConfig)
    state_path: Path | None = None
    identity: dict = field(default_factory=dict)  # what the state must match to be resumed

    def __post_init__(self):
        h, w = self.image.shape[:2]
        self.reader = array_reader(self.image)
        self.graph = GlobalGraph(self.config.merge_radius)
        self.queue: list[Pose] = seed_poses(w, h, self.config.seed_spacing, self.config.seed_headings,
                                            self.config.margin)
        self.queue.reverse()  # popped from the end: the first seed first
        self.driven: list[Pose] = []
        self.elapsed = 0.0
        self.resumed = False
        self._driven_grid: dict[tuple[int, int], list[int]] = {}
        if self.state_path is not None and Path(self.state_path).is_file():
            self._load()

    # ------------------------------------------------------------------ state
    def _state(self) -> dict:
        return {"version": STATE_VERSION, "identity": self.identity, "config": asdict(self.config),
                "graph": self.graph.state(), "queue": [list(p) for p in self.queue],
                "driven": [list(p) for p in self.driven], "elapsed": self.elapsed}

    def _load(self) -> None:
        state = safe_load_pickle(self.state_path)
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            raise ValueError(f"{self.state_path}: not an algt map state (delete it to start afresh)")
        if state["identity"] != self.identity or state["config"] != asdict(self.config):
            raise ValueError(f"{self.state_path}: a run with other inputs or settings "
                             f"({state['identity']}); use another --out or delete the state to start afresh")
        self.graph = GlobalGraph.from_state(state["graph"])
        self.queue = [tuple(p) for p in state["queue"]]
        self.driven = []
        for p in state["driven"]:
            self._mark_driven(tuple(p))
        self.elapsed = float(state["elapsed"])
        self.resumed = True

    def save(self) -> None:
        if self.state_path is not None:
            atomic_write(self.state_path, pickle.dumps(self._state(), protocol=4))

    # ------------------------------------------------------------------ driving
    def _cell(self, x: float, y: float) -> tuple[int, int]:
        r = self.config.revisit_radius
        return int(x // r), int(y // r)

    def _mark_driven(self, pose: Pose) -> None:
        self._driven_grid.setdefault(self._cell(pose[0], pose[1]), []).append(len(self.driven))
        self.driven.append(pose)

    def _was_driven(self, pose: Pose) -> bool:
        cx, cy = self._cell(pose[0], pose[1])
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                for k in self._driven_grid.get((cx + dx, cy + dy), ()):
                    x, y, h = self.driven[k]
                    if math.hypot(x - pose[0], y - pose[1]) <= self.config.revisit_radius and \
                            abs(_wrap(h - pose[2])) < self.config.revisit_angle:
                        return True
        return False

    def _inside(self, x: float, y: float) -> bool:
        h, w = self.image.shape[:2]
        m = self.config.margin
        return m <= x < w - m and m <= y < h - m

    def _next_batch(self) -> list[Pose]:
        batch: list[Pose] = []
        budget = self.config.max_poses - len(self.driven)
        while self.queue and len(batch) < min(self.config.batch_size, budget):
            pose = self.queue.pop()
            if self.graph.covered(pose[0], pose[1], pose[2], self.config.covered_radius,
                                  self.config.revisit_angle):
                continue
            if not self._was_driven(pose):
                self._mark_driven(pose)
                batch.append(pose)
        return batch

    def _frontier(self, merged: list[int]) -> list[Pose]:
        """New poses at the merged nodes that are leaves of the global graph."""
        out_nodes = {u for u, _ in self.graph.edges}
        leaves = [n for n in dict.fromkeys(merged) if n not in out_nodes]
        if not leaves:
            return []
        wanted = set(leaves)
        incoming: dict[int, list[int]] = {}
        for u, v in self.graph.edges:
            if v in wanted:
                incoming.setdefault(v, []).append(u)
        poses = []
        for n in leaves:
            if n not in incoming:
                continue
            x, y = self.graph.position(n)
            dx = dy = 0.0
            for u in incoming[n]:
                ux, uy = self.graph.position(u)
                dx, dy = dx + x - ux, dy + y - uy
            pose = (x, y, math.atan2(dy, dx))
            if self._inside(x, y) and not self._was_driven(pose):
                poses.append(pose)
        return poses

    def step(self) -> int:
        """Drive one batch of poses; returns how many (0: done)."""
        t0 = time.perf_counter()
        batch = self._next_batch()
        if not batch:
            return 0
        contexts = np.stack([warp_window(self.reader, ego_affine(*pose)) for pose in batch])
        graphs = self.driver.predict(contexts, batch)
        new_poses: list[Pose] = []
        for pose, roi_graph in zip(batch, graphs):
            if roi_graph.number_of_nodes() == 0:
                continue
            image_graph = graph_to_frame(roi_graph, cv2.invertAffineTransform(_roi_affine(pose)))
            mapping = self.graph.merge(image_graph)
            new_poses.extend(self._frontier(list(mapping.values())))
        # depth first: the new poses are driven before the remaining seeds, first one first
        self.queue.extend(reversed(new_poses))
        self.elapsed += time.perf_counter() - t0
        return len(batch)

    def run(self, progress: Callable[[int, int], None] | None = None) -> None:
        """Drive until done or the budget is spent; ``progress(driven, queued)`` after each batch."""
        batches = 0
        while True:
            n = self.step()
            if n == 0:
                break
            batches += 1
            if batches % self.config.checkpoint_every == 0:
                self.save()
            if progress:
                progress(len(self.driven), len(self.queue))
        self.save()

    @property
    def done(self) -> bool:
        return not self.queue or len(self.driven) >= self.config.max_poses
