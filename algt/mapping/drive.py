"""Driving a successor-graph predictor over a whole aerial image: the ``algt map`` pipeline.

Poses are ``(x, y, heading)`` in image pixels (0.15 m/px) and radians (image axes, y down). For
each pose, the 512x512 context crop rotated so that the pose faces up (exactly as the samples
are cut, :func:`algt.data.extract.ego_affine`) goes to the driver, which returns a successor
graph in ROI pixels; the graph is mapped back to image pixels and merged into one
:class:`~algt.mapping.graph.GlobalGraph` (nodes within the merge radius fused, positions
averaged, edges directed). Every new leaf of the merged graph that lies inside the image and is
not near a pose already driven becomes a new pose, driven next (lanes are followed depth first).

Seeding rules (``MapConfig.seeding``):

- ``"consensus"`` (the default; ``algt map --oracle`` defaults to ``"grid"``): candidate poses on a grid every ``seed_spacing`` px inside the image
  margin, ``seed_headings`` headings each (0, 45, 90, ... degrees), are predicted first, and only
  to vote: their successor graphs fill a :class:`~algt.mapping.support.LaneSupport` map (the
  fraction of the poses that see a place which predict a lane there in a direction). The seeds
  are the peaks of its vote fraction >= ``seed_min_support`` (:meth:`LaneSupport.seeds`:
  strongest first, one per ``seed_nms_radius`` px and direction); a leaf is driven on only where the support in its
  direction is >= ``leaf_min_support``, and from every driven pose only the predicted nodes with
  support >= ``keep_min_support`` reached from a supported start through supported nodes are
  merged (each path cut where the support drops; 0: no support cut). A successor model predicts
  confident paths from every pose, also off the lanes; the agreement of many poses is what tells
  real lanes apart (``bench/map_seeding.py`` measures it). A model that predicts lane masks (mask
  head or ego-lane regressor: :class:`ModelDriver` passes them on) also fills the support's lane
  probability from the same candidates, and seeds, driven leaves and kept nodes then also need a
  lane probability >= ``lane_min_prob`` (0: off): the lane mask says where lanes are, the votes
  which way they run.
- ``"grid"``: every candidate pose is a seed and every prediction is merged whole (the first rule;
  a pose whose crop shows no lane gives the model's best guess, the oracle driver nothing).

With ``lateral_offset`` > 0 (a model's default), when no pose is left, the lanes mapped so far give
new poses one lane width (``lateral_offset`` px) to either side, every ``lateral_spacing`` px along
them, facing their way, where no mapped lane lies within half that width and the lane masks say
lane (``lateral_min_prob``); they are driven like seeds, ``lateral_passes`` times. A successor
model follows the lane its pose is on, and the consensus seeds land on the lanes that many voting
poses snap to, so on a road of three or more lanes one way the inner lanes may get no seed at all.

The run stops when no pose is left or ``max_poses`` poses were driven. The whole state (driven
poses, queue, graph) is written to ``state_path`` after every ``checkpoint_every`` batches, so a
killed run resumes where its last checkpoint was.
"""

from __future__ import annotations

import math
import pickle
import time
from dataclasses import asdict, dataclass, field, replace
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
from algt.graph import CONTEXT_SIZE, ROI_OFFSET, wrap_angle
from algt.fileio import atomic_write
from algt.graph.io import safe_load_pickle
from algt.mapping.field import LaneField
from algt.mapping.graph import GlobalGraph
from algt.mapping.support import LaneSupport
from algt.mapping.trace import TraceConfig, trace_lane_graph

__all__ = ["MapConfig", "Driver", "ModelDriver", "OracleDriver", "MapRun", "seed_poses", "context_crops"]

Pose = tuple[float, float, float]
STATE_VERSION = 4
SEEDING_RULES = ("consensus", "grid")
MAP_AGGREGATION_RULES = ("merge", "field")


@dataclass
class MapConfig:
    """Settings of one mapping run (pixels at 0.15 m/px, radians)."""

    seed_spacing: int = 96
    seed_headings: int = 8
    border_seeds: bool | None = None  # also candidates along the image border, facing in (seed_poses);
    #                                   None: the driver's default_border_seeds
    merge_radius: float | None = None  # node fusion (px); None: the driver's default_merge_radius
    max_poses: int = 20000
    batch_size: int = 16
    margin: int = 8  # poses closer than this to the image border are not driven
    revisit_radius: float = 12.0  # a pose this close to a driven one ...
    revisit_angle: float = 0.6  # ... with a heading this close is not driven again
    upstream_step: float | None = None  # > 0: a prediction whose start joins no mapped lane is also driven
    #                                     from this many px upstream of it (up to the image margin), so a lane
    #                                     entering the image is predicted from the border on; 0: off;
    #                                     None: the driver's default_upstream_step
    covered_radius: float = 0.0  # > 0: a pose on a lane mapped already (a node this close, not behind it,
    #                              with an outgoing edge within revisit_angle) is not driven; 0: off, every
    #                              lane is predicted from several poses, which the field's consensus needs
    checkpoint_every: int = 4  # batches between state checkpoints
    seeding: str = "consensus"  # "consensus" or "grid" (module docstring)
    seed_min_support: float = 0.065  # consensus: a support peak this high is a seed
    keep_min_support: float = 0.01  # consensus: a predicted path is cut where its support drops below
    leaf_min_support: float = 0.05  # consensus: a leaf with less support is not driven on
    lane_min_prob: float = 0.3  # consensus with a lane-mask model: nodes, leaves and seeds need this lane probability
    seed_nms_radius: float = 16.0  # consensus: px between seeds of similar direction
    support_cell: float = 8.0  # LaneSupport grid (px), direction bins, window (cells)
    support_bins: int = 8
    support_box: int = 3
    aggregation: str | None = None  # "field": lanes traced along the accumulated evidence; "merge": the
    #                                 fused graph; None: the driver's default_aggregation
    field_cell: float = 2.0  # LaneField grid (px), direction bins, smoothing (px)
    field_bins: int = 24
    field_sigma: float = 2.0
    trace: TraceConfig | None = None  # the field's tracer; None: the driver's default_trace
    lateral_offset: float | None = None  # > 0: after the drive, poses this many px (a lane width) beside the
    #                                      mapped lanes, where no lane is mapped (module docstring); 0: off;
    #                                      None: the driver's default_lateral_offset
    lateral_spacing: float = 48.0  # px along a mapped lane between its lateral poses
    lateral_min_prob: float = 0.5  # a lateral pose needs this lane probability (with a lane-mask model)
    lateral_passes: int = 2  # lateral poses from the lanes mapped after each pass: the next lane over

    def __post_init__(self):
        if self.seeding not in SEEDING_RULES:
            raise ValueError(f"unknown seeding rule {self.seeding!r}; choose one of {SEEDING_RULES}")
        if self.aggregation is not None and self.aggregation not in MAP_AGGREGATION_RULES:
            raise ValueError(f"unknown aggregation {self.aggregation!r}; choose one of {MAP_AGGREGATION_RULES}")
        if isinstance(self.trace, dict):  # from a saved state or a summary
            self.trace = TraceConfig(**self.trace)
        if not (isinstance(self.lateral_passes, (int, np.integer)) and self.lateral_passes >= 0):
            raise ValueError(f"lateral_passes must be an integer >= 0, got {self.lateral_passes}")
        for name in ("max_poses", "batch_size", "seed_spacing", "seed_headings", "checkpoint_every"):
            if not (isinstance(getattr(self, name), (int, np.integer)) and getattr(self, name) >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {getattr(self, name)}")
        for name in ("seed_min_support", "keep_min_support", "leaf_min_support", "lane_min_prob",
                     "lateral_min_prob"):  # fractions
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1] (a fraction), got {getattr(self, name)}")
        if not 0 <= self.seed_nms_radius < math.inf:
            raise ValueError(f"seed_nms_radius must be >= 0 px and finite, got {self.seed_nms_radius}")
        if self.upstream_step is not None and not 0 <= self.upstream_step < math.inf:
            raise ValueError(f"upstream_step must be >= 0 px and finite, got {self.upstream_step}")
        if self.lateral_offset is not None and not 0 <= self.lateral_offset < math.inf:
            raise ValueError(f"lateral_offset must be >= 0 px and finite, got {self.lateral_offset}")
        if not 0 < self.lateral_spacing < math.inf:
            raise ValueError(f"lateral_spacing must be > 0 px and finite, got {self.lateral_spacing}")
        if self.merge_radius is not None and not 0 < self.merge_radius < math.inf:
            raise ValueError(f"merge_radius must be > 0 px and finite, got {self.merge_radius}")


class Driver(Protocol):
    """Successor graphs (ROI pixels) for a batch of context crops and their poses.

    ``context_extent``: the side (px) of the central square of each 512 px context crop that the
    driver reads (the run warps only that much of the image, :func:`context_crops`; 0: the driver
    reads no pixels). A driver may set what a run whose config leaves them None uses:
    ``default_merge_radius`` (px, else 6), ``default_aggregation`` (else "merge"),
    ``default_trace`` (a :class:`TraceConfig`), ``default_border_seeds`` (else False),
    ``default_upstream_step`` and ``default_lateral_offset`` (px, else 0)."""

    context_extent: int

    def predict(self, contexts: np.ndarray, poses: Sequence[Pose]) -> list[nx.DiGraph]: ...


class ModelDriver:
    """A trained ALGT model: the aggregated successor graph of each crop (batched inference) from
    the central ``context_extent`` px of its context (the model's view; a larger crop is cut to it), with
    the model's paths in its attributes (``graph.graph["scores"]`` (P,), ``graph.graph["points"]``
    (P, K, 2) ROI px); a model with lane masks adds its context-lane probability
    (``graph.graph["lane_prob"]``, (s, s), over the ``graph.graph["lane_extent"]`` px square at the
    context's centre)."""

    # one lane predicted from different poses lands a few px apart: a wider fusion radius than the
    # oracle's merges those near-duplicates (README "algt map": 6 -> 10 px on the seed-0 tiles,
    # GEO precision +0.04, APLS +0.04)
    default_merge_radius = 10.0
    # a model's single predictions are noisy: the lanes the predictions of several poses agree on
    # (docs/mapping.md: on the tuning worlds the field at 2 votes doubles TOPO precision and halves the
    # off-lane, wrong-way and duplicated edges of the fused graph)
    default_aggregation = "field"
    # a lane starts where 2.25 predictions agree (2.0 before the lateral poses, whose extra evidence moves the
    # precision / recall frontier out: tune21, docs/mapping.md)
    default_trace = TraceConfig(seed_strength=2.25, stop_strength=0.5)
    # border poses see mostly padding beyond the image: with the model they move precision and recall
    # by +-0.04 either way on the tuning worlds (docs/mapping.md), so they are off
    default_border_seeds = False
    # a successor prediction starts at its pose: a lane entering the image is seen from the first pose on
    # it, so each lane start is also driven from 64 px upstream, up to the border (tune21, docs/mapping.md:
    # GEO recall 0.738 -> 0.762, TOPO recall 0.473 -> 0.498; the GT lane within 96 px of the border is
    # where the map missed most)
    default_upstream_step = 64.0
    # the inner lanes of a road of three or more lanes one way get few consensus seeds: after the drive the
    # lanes one width (22 px, 3.3 m) beside the mapped ones are driven too (tune21, docs/mapping.md)
    default_lateral_offset = 22.0

    def __init__(self, model, postprocess: Callable, device, amp: str = "none"):
        # load torch: kept out of 'algt map --help'
        from algt.data.view import view_extent
        from algt.device import amp_available
        from algt.models import inference_copy

        if not amp_available(amp, device):
            raise ValueError(f"amp {amp!r} is not available on {device.type}: choose none or bf16"
                             + (" (fp16 needs a CUDA device)" if amp == "fp16" else ""))
        self.model = inference_copy(model)  # BatchNorms folded: ~20 % faster, the same outputs up to rounding
        self.postprocess, self.device, self.amp = postprocess, device, amp
        self.context_extent = view_extent(CONTEXT_SIZE, model.input_crop)  # the context px the model sees
        self.lane_extent = float(self.context_extent)  # ... and its lane masks cover

    def predict(self, contexts: np.ndarray, poses: Sequence[Pose]) -> list[nx.DiGraph]:
        """``contexts`` (B, s, s, 3) uint8: context crops (s = 512) or their central
        ``context_extent`` px (what :func:`context_crops` warps for this driver)."""
        import torch

        from algt.engine import predict_batch

        images = view_images(contexts, self.context_extent)
        with torch.no_grad():
            out = predict_batch(self.model, self.postprocess, images.to(self.device), self.amp)
        graphs = [p["graph"] for p in out]
        for graph, p in zip(graphs, out):
            # every path the model predicted, kept or not: (P,) existence scores, (P, K, 2) ROI px
            graph.graph["scores"], graph.graph["points"] = p["scores"].reshape(-1), p["points"]
            if "lane_prob" in p:  # the model's context-lane mask, over its view at the context's centre
                graph.graph["lane_prob"], graph.graph["lane_extent"] = p["lane_prob"], self.lane_extent
        return graphs


class OracleDriver:
    """The driving oracle: the GT successor graph at each pose instead of a prediction.

    The pose snaps to the nearest GT node within ``snap_radius`` px (default: half the diagonal of
    the default seed grid, so every lane is in reach of a seed) whose heading differs by less
    than ``max_angle``; its successor tree within 300 px, cropped to the ROI, is the answer (the
    same target the samples carry). Gives the aggregation's upper bound.
    """

    # GT paths agree exactly; a wider radius fuses lanes that meet at junctions (10 px: APLS 0.847 -> 0.807
    # on the seed-0 austin tile)
    default_merge_radius = 6.0
    # exact predictions: the fused graph is the GT's own nodes; a lane one pose saw counts (one vote)
    default_aggregation = "merge"
    default_trace = TraceConfig()
    # the lanes entering the image are seen from the border (tune21: GEO recall 0.866 -> 0.899)
    default_border_seeds = True
    default_upstream_step = 0.0  # the border poses see the lanes entering the image
    default_lateral_offset = 0.0  # every grid pose seeds: the oracle reaches every lane from the grid
    context_extent = 0  # reads the GT, not the image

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
                if np.isfinite(d) and abs(wrap_angle(self.heading[i] - h)) < self.max_angle:
                    start = self.nodes[i]
                    break
            if start is None:
                out.append(nx.DiGraph())
                continue
            tree = list(reach_distances(self.gt, start, SUCCESSOR_RADIUS_PX))
            roi = crop_to_roi(graph_to_frame(self.gt.subgraph(tree), _roi_affine((x, y, h))))
            out.append(roi)
        return out


def context_crops(reader, poses: Sequence[Pose], extent: int = CONTEXT_SIZE) -> np.ndarray:
    """The central ``extent`` px of the context crop at each pose: (B, extent, extent, C) from the
    window ``reader`` (:func:`algt.data.extract.array_reader`); ``extent`` 512 is the whole crop
    (:func:`algt.data.extract.ego_affine`), 0 gives (B, 0, 0, 3)."""
    if extent <= 0:
        return np.zeros((len(poses), 0, 0, 3), dtype=np.uint8)
    crops = []
    for pose in poses:
        m = ego_affine(*pose)
        m[:, 2] -= (CONTEXT_SIZE - extent) // 2
        crops.append(warp_window(reader, m, size=extent))
    return np.stack(crops)


def view_images(contexts: np.ndarray, extent: int):
    """``contexts`` (B, s, s, 3) uint8 -> (B, 3, e, e) float tensor in [0, 1] of their central
    ``extent`` px (e = min(extent, s)), cut before the float conversion (4x fewer pixels for a
    256 px view of 512 px crops)."""
    import torch

    side = contexts.shape[1]
    if side > extent:
        lo = (side - extent) // 2
        contexts = contexts[:, lo:lo + extent, lo:lo + extent]
    return torch.from_numpy(np.ascontiguousarray(contexts)).permute(0, 3, 1, 2).float().div(255.0)


def _edge_array(graph: nx.DiGraph) -> np.ndarray:
    """``(E, 4)`` float32 ``x0, y0, x1, y1`` of the edges of ``graph`` (node ``pos``)."""
    pos = graph.nodes(data="pos")
    out = [(*pos[u][:2], *pos[v][:2]) for u, v in graph.edges]
    return np.asarray(out, dtype=np.float32).reshape(-1, 4)


def _roi_affine(pose: Pose) -> np.ndarray:
    """2x3 affine image px -> ROI px of the crop at ``pose``."""
    m = ego_affine(*pose)
    m[:, 2] -= ROI_OFFSET
    return m


def seed_poses(width: int, height: int, spacing: int, headings: int, margin: int,
               border: bool = False) -> list[Pose]:
    """The seeding rule: a grid every ``spacing`` px (centred), ``headings`` directions each; with
    ``border``, also poses every ``spacing`` px along each side of the image, ``margin`` px in,
    facing inwards and 45 degrees to either side of that.

    A successor prediction covers only what lies ahead of its pose, so a lane that enters the image
    is seen by the grid only from its first grid pose on (``margin + spacing / 2`` px in), and one
    along the border hardly at all: the border poses see both from the edge."""
    if spacing < 1 or headings < 1:
        raise ValueError("seed spacing and headings must be >= 1")
    xs = np.arange(margin + spacing / 2, width - margin, spacing)
    ys = np.arange(margin + spacing / 2, height - margin, spacing)
    poses = [(float(x), float(y), 2 * math.pi * k / headings) for y in ys for x in xs for k in range(headings)]
    if border and len(xs) and len(ys):
        left, right, top, bottom = float(margin), float(width - margin - 1), float(margin), float(height - margin - 1)
        for t in (0.0, -math.pi / 4, math.pi / 4):  # lanes entering obliquely or running along the border too
            poses += [(float(x), top, math.pi / 2 + t) for x in xs] + [(float(x), bottom, -math.pi / 2 + t) for x in xs]
            poses += [(left, float(y), 0.0 + t) for y in ys] + [(right, float(y), math.pi + t) for y in ys]
    return poses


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
        self.config = self._resolved(self.config)
        self.reader = array_reader(self.image)
        self._extent = int(getattr(self.driver, "context_extent", CONTEXT_SIZE))
        self.graph = GlobalGraph(self.config.merge_radius)
        grid = seed_poses(w, h, self.config.seed_spacing, self.config.seed_headings, self.config.margin,
                          self.config.border_seeds)
        self.support: LaneSupport | None = None
        self.candidates: list[Pose] = []  # consensus: poses still to vote, popped from the end
        self.voted = 0
        self.seeds: list[Pose] = []
        if self.config.seeding == "consensus":
            self.support = LaneSupport(w, h, self.config.support_cell, self.config.support_bins,
                                       self.config.support_box)
            self.candidates = grid[::-1]
            self.queue: list[Pose] = []
        else:
            self.queue = grid[::-1]  # popped from the end: the first seed first
        self.driven: list[Pose] = []
        self.evidence: list[np.ndarray] = []  # per merged prediction: (E, 4) float32 edges x0, y0, x1, y1 (image px)
        self.elapsed = 0.0
        self.lateral_done = 0  # lateral passes queued so far
        self.resumed = False
        self._driven_grid: dict[tuple[int, int], list[int]] = {}
        if self.state_path is not None and Path(self.state_path).is_file():
            try:
                self._load()
            except (KeyError, TypeError, AttributeError, IndexError, ValueError) as exc:  # a damaged state
                if isinstance(exc, ValueError) and str(self.state_path) in str(exc):
                    raise
                raise ValueError(f"{self.state_path}: a damaged map state ({type(exc).__name__}: {exc}); "
                                 "delete it to start afresh") from None

    def _resolved(self, config: MapConfig) -> MapConfig:
        """``config`` with the driver's defaults where it leaves a setting None."""
        resolved = {"merge_radius": float(getattr(self.driver, "default_merge_radius", 6.0)),
                    "aggregation": getattr(self.driver, "default_aggregation", "merge"),
                    "trace": getattr(self.driver, "default_trace", TraceConfig()),
                    "border_seeds": bool(getattr(self.driver, "default_border_seeds", False)),
                    "upstream_step": float(getattr(self.driver, "default_upstream_step", 0.0)),
                    "lateral_offset": float(getattr(self.driver, "default_lateral_offset", 0.0))}
        return replace(config, **{k: v for k, v in resolved.items() if getattr(config, k) is None})

    # ------------------------------------------------------------------ state
    def _state(self) -> dict:
        return {"version": STATE_VERSION, "identity": self.identity, "config": asdict(self.config),
                "graph": self.graph.state(), "queue": [list(p) for p in self.queue],
                "driven": [list(p) for p in self.driven], "elapsed": self.elapsed,
                "support": self.support.state() if self.support is not None else None,
                "candidates": [list(p) for p in self.candidates], "voted": self.voted,
                "seeds": [list(p) for p in self.seeds], "evidence": self.evidence, "lateral_done": self.lateral_done}

    def _load(self) -> None:
        state = safe_load_pickle(self.state_path)
        if not isinstance(state, dict) or state.get("version") != STATE_VERSION:
            raise ValueError(f"{self.state_path}: not an algt map state (delete it to start afresh)")
        # a setting the state lacks (written before the setting existed) counts as today's default
        saved = asdict(self._resolved(MapConfig(**state["config"])))
        if state["identity"] != self.identity or saved != asdict(self.config):
            raise ValueError(f"{self.state_path}: a run with other inputs or settings "
                             f"({state['identity']}); use another --out or delete the state to start afresh")
        self.graph = GlobalGraph.from_state(state["graph"])
        self.queue = [tuple(p) for p in state["queue"]]
        self.driven = []
        for p in state["driven"]:
            self._mark_driven(tuple(p))
        self.elapsed = float(state["elapsed"])
        self.support = LaneSupport.from_state(state["support"]) if state["support"] is not None else None
        self.candidates = [tuple(p) for p in state["candidates"]]
        self.voted = int(state["voted"])
        self.seeds = [tuple(p) for p in state["seeds"]]
        self.evidence = list(state["evidence"])
        self.lateral_done = int(state.get("lateral_done", 0))  # a state from before the lateral poses: none yet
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
                            abs(wrap_angle(h - pose[2])) < self.config.revisit_angle:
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
            if self.config.covered_radius > 0 and self.graph.covered(
                    pose[0], pose[1], pose[2], self.config.covered_radius, self.config.revisit_angle):
                continue
            if not self._was_driven(pose):
                self._mark_driven(pose)
                batch.append(pose)
        return batch

    def _frontier(self, merged: list[int]) -> list[Pose]:
        """New poses at the merged nodes that are leaves of the global graph."""
        succ, pred = self.graph.succ, self.graph.pred  # kept by the graph: no scan of all its edges per pose
        leaves = [n for n in dict.fromkeys(merged) if not succ.get(n)]
        incoming = {n: sorted(pred[n]) for n in leaves if pred.get(n)}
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
            if self._accept(pose):
                poses.append(pose)
        return poses

    def _upstream(self, roots: list[int]) -> list[Pose]:
        """New poses ``upstream_step`` px behind the merged start nodes that no mapped lane leads
        into, facing along their lane (moved forward to the image margin where the step would leave
        the image; none when less than a quarter step is left), where the lane masks say lane."""
        succ, pred = self.graph.succ, self.graph.pred
        h, w = self.image.shape[:2]
        m = self.config.margin
        poses = []
        for n in dict.fromkeys(roots):
            if pred.get(n) or not succ.get(n):
                continue
            x, y = self.graph.position(n)
            dx = dy = 0.0
            for v in sorted(succ[n]):
                vx, vy = self.graph.position(v)
                dx, dy = dx + vx - x, dy + vy - y
            norm = math.hypot(dx, dy)
            if norm == 0:
                continue
            ux, uy = dx / norm, dy / norm
            step = self.config.upstream_step
            for axis_pos, axis_dir, low, high in ((x, ux, m, w - m - 1), (y, uy, m, h - m - 1)):
                if axis_dir > 0:  # going back moves towards `low`
                    step = min(step, (axis_pos - low) / axis_dir)
                elif axis_dir < 0:
                    step = min(step, (axis_pos - high) / axis_dir)
            if step < 0.25 * self.config.upstream_step:
                continue
            pose = (x - step * ux, y - step * uy, math.atan2(uy, ux))
            if self._inside(pose[0], pose[1]) and self._on_lanes(np.array([pose[:2]]))[0] \
                    and not self._was_driven(pose):
                poses.append(pose)
        return poses

    def _lateral(self) -> list[Pose]:
        """Poses ``lateral_offset`` px to either side of the lanes of :meth:`lane_graph`, every
        ``lateral_spacing`` px along them, facing their way: where no mapped lane (either way) lies
        within half the offset, the lane probability is >= ``lateral_min_prob`` and no pose was driven."""
        lanes = self.lane_graph()
        if lanes.number_of_edges() == 0:
            return []
        pos = lanes.nodes(data="pos")
        a = np.array([pos[u][:2] for u, _ in lanes.edges], dtype=np.float64)
        d = np.array([pos[v][:2] for _, v in lanes.edges], dtype=np.float64) - a
        length = np.hypot(d[:, 0], d[:, 1])
        # one point every lateral_spacing px of lane: where the running length passes a multiple of it
        end = np.cumsum(length)
        marks = np.arange(0.5, end[-1] / self.config.lateral_spacing) * self.config.lateral_spacing
        edge = np.searchsorted(end, marks, side="right")
        t = ((marks - (end - length)[edge]) / np.maximum(length[edge], 1e-9))[:, None]
        xy, heading = a[edge] + t * d[edge], np.arctan2(d[edge, 1], d[edge, 0])
        mapped = cKDTree(np.concatenate([a + f * d for f in np.linspace(0.0, 1.0, 8)]))
        offset = self.config.lateral_offset
        poses = []
        for side in (1.0, -1.0):
            q = xy + side * offset * np.stack([-np.sin(heading), np.cos(heading)], axis=1)
            ok = np.array([self._inside(x, y) for x, y in q], dtype=bool) & (mapped.query(q)[0] > offset / 2)
            if self.support is not None and self.support.has_lanes:
                ok &= self.support.lane_values(q) >= self.config.lateral_min_prob
            poses.extend((float(x), float(y), float(h)) for (x, y), h, good in zip(q, heading, ok)
                         if good and not self._was_driven((x, y, h)))
        return poses

    def _accept(self, pose: Pose) -> bool:
        """Whether a new pose is driven: inside the image, not driven already and, with consensus,
        where the predictions agree on a lane going on in its direction."""
        x, y, _ = pose
        if self.support is not None and (self.support.value(*pose) < self.config.leaf_min_support
                                         or not self._on_lanes(np.array([[x, y]]))[0]):
            return False  # consensus: the predictions do not agree on a lane going on from here
        return self._inside(x, y) and not self._was_driven(pose)

    def _vote(self) -> int:
        """Consensus seeding: predict one batch of candidate poses into the lane support; after the
        last one, its peaks become the seeds. Returns how many candidates were predicted."""
        t0 = time.perf_counter()
        batch = [self.candidates.pop() for _ in range(min(self.config.batch_size, len(self.candidates)))]
        if batch:
            contexts = context_crops(self.reader, batch, self._extent)
            for pose, roi_graph in zip(batch, self.driver.predict(contexts, batch)):
                to_image = cv2.invertAffineTransform(_roi_affine(pose))
                self.support.add(to_image, graph_to_frame(roi_graph, to_image))
                if "lane_prob" in roi_graph.graph:
                    self.support.add_lanes(to_image, roi_graph.graph["lane_prob"], roi_graph.graph["lane_extent"])
            self.voted += len(batch)
        if not self.candidates:
            self.support.finalize()
            seeds = self.support.seeds(self.config.seed_min_support, self.config.seed_nms_radius, self.config.margin)
            xy = np.array([s[:2] for s in seeds], dtype=np.float64).reshape(-1, 2)
            self.seeds = [s for s, good in zip(seeds, self._on_lanes(xy)) if good]
            self.queue = self.seeds[::-1]
        self.elapsed += time.perf_counter() - t0
        return len(batch)

    def _on_lanes(self, xy: np.ndarray) -> np.ndarray:
        """Whether the lane probability at ``xy`` (N, 2) image px is >= ``lane_min_prob`` (all True
        without lane masks or with the threshold 0)."""
        if self.support is None or not self.support.has_lanes or self.config.lane_min_prob <= 0:
            return np.ones(len(xy), dtype=bool)
        return self.support.lane_values(xy) >= self.config.lane_min_prob

    def _supported(self, graph: nx.DiGraph) -> nx.DiGraph:
        """``graph`` (image px) cut where the lane support in a node's direction (to its first
        successor, else from its first predecessor) drops below ``keep_min_support`` or the lane
        probability below ``lane_min_prob``: the nodes reached from a supported start node through
        supported nodes, edges between them."""
        nodes, xy, heading = [], [], []
        for n, pos in graph.nodes(data="pos"):
            nxt = next(iter(graph.successors(n)), None)
            a, b = (n, nxt) if nxt is not None else (next(iter(graph.predecessors(n)), None), n)
            if a is None:
                continue  # an isolated node: nothing to merge anyway
            pa, pb = graph.nodes[a]["pos"], graph.nodes[b]["pos"]
            nodes.append(n)
            xy.append(pos[:2])
            heading.append(math.atan2(float(pb[1] - pa[1]), float(pb[0] - pa[0])))
        if not nodes:
            return nx.DiGraph()
        xy = np.asarray(xy, dtype=np.float64)
        values = self.support.values(xy, np.asarray(heading))
        on_lanes = self._on_lanes(xy)
        supported = {n for n, v, ok in zip(nodes, values, on_lanes) if v >= self.config.keep_min_support and ok}
        # each path is cut at its first unsupported node: what stays hangs together from its start
        stack = [n for n in supported if graph.in_degree(n) == 0]
        keep = set(stack)
        while stack:
            for v in graph.successors(stack.pop()):
                if v in supported and v not in keep:
                    keep.add(v)
                    stack.append(v)
        return graph.subgraph(keep).copy()

    def step(self) -> int:
        """Vote with one batch of candidates (consensus seeding) or drive one batch of poses;
        returns how many (0: done)."""
        if self.support is not None and not self.support.finalized:
            voted = self._vote()
            if voted:
                return voted
        t0 = time.perf_counter()
        batch = self._next_batch()
        while not batch and self._lateral_pending():
            self.lateral_done += 1
            self.queue.extend(reversed(self._lateral()))
            batch = self._next_batch()
        if not batch:
            return 0
        graphs = self.driver.predict(context_crops(self.reader, batch, self._extent), batch)
        new_poses: list[Pose] = []
        for pose, roi_graph in zip(batch, graphs):
            if roi_graph.number_of_nodes() == 0:
                continue
            image_graph = graph_to_frame(roi_graph, cv2.invertAffineTransform(_roi_affine(pose)))
            if self.support is not None:
                image_graph = self._supported(image_graph)
            self.evidence.append(_edge_array(image_graph))
            mapping = self.graph.merge(image_graph)
            new_poses.extend(self._frontier(list(mapping.values())))
            if self.config.upstream_step > 0:
                roots = [mapping[n] for n in image_graph.nodes if image_graph.in_degree(n) == 0 and n in mapping]
                new_poses.extend(self._upstream(roots))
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
                progress(len(self.driven) + self.voted, len(self.queue) + len(self.candidates))
        self.save()

    def lane_graph(self) -> nx.DiGraph:
        """The run's lane graph (``pos`` in image px): with ``aggregation`` "field",
        lanes traced along the field of every merged prediction (:mod:`algt.mapping.field`,
        :mod:`algt.mapping.trace`), gated by the lane probability where the model gives one;
        with "merge", the fused graph itself."""
        if self.config.aggregation == "merge":
            return self.graph.to_networkx()
        return trace_lane_graph(self.lane_field(), self.config.trace)

    def lane_field(self) -> LaneField:
        """The finalised :class:`LaneField` of every prediction merged so far."""
        h, w = self.image.shape[:2]
        lanes = LaneField(w, h, self.config.field_cell, self.config.field_bins, self.config.field_sigma)
        if self.evidence:
            edges = np.concatenate(self.evidence).astype(np.float64)
            lanes.add_segments(edges[:, :2], edges[:, 2:])
        keep = None
        if self.support is not None and self.support.has_lanes and self.config.lane_min_prob > 0:
            rows, cols = lanes.shape
            cy, cx = np.mgrid[0:rows, 0:cols]
            xy = np.stack([(cx.ravel() + 0.5) * lanes.cell, (cy.ravel() + 0.5) * lanes.cell], axis=1)
            keep = (self.support.lane_values(xy) >= self.config.lane_min_prob).reshape(rows, cols)
        lanes.finalize(keep)
        return lanes

    def _lateral_pending(self) -> bool:
        """Whether a lateral pass is still to be queued (on, passes left, pose budget left)."""
        return (self.config.lateral_offset > 0 and self.lateral_done < self.config.lateral_passes
                and len(self.driven) < self.config.max_poses)

    @property
    def done(self) -> bool:
        return not self.candidates and (len(self.driven) >= self.config.max_poses
                                        or (not self.queue and not self._lateral_pending()))
