"""Python use of a trained model: :class:`Predictor`.

    import algt
    predictor = algt.Predictor.from_checkpoint("runs/demo/train/checkpoint-last.pt")
    pred = predictor.predict("crop.png")                  # successor graph from the default pose
    pred = predictor.predict(rgb, pose=(900, 1400, 45))   # any image, pose (x, y, heading in degrees)
    pred.graph, pred.paths, pred.scores                   # DiGraph, every path, their scores
    lanes = predictor.map("area.tif")                     # the lane graph of a whole image

Frames. Images are ``(H, W, 3)`` uint8 RGB arrays at the model's 0.15 m/px, or files (PNG/JPEG/
GeoTIFF, :func:`algt.mapping.io.load_aerial_image`; ``gsd`` resamples a file of another
resolution). Every coordinate given or returned is in pixels of the input image: x right, y down,
pixel centres at integers. A pose is ``(x, y, heading)``: the ego position and its heading in
degrees clockwise from up (0 = up, north on a north-up image; 90 = right, east). The default
pose is the samples' convention: the image centred in the 512x512 context, the ego at the
bottom centre of the central 256x256 ROI facing up (for a 512 context crop exactly the ego of a
sample; for a 256 ROI crop the bottom centre of the image). The model sees the 512x512 context
around the pose, rotated so that the heading points up (:func:`algt.data.extract.ego_affine`);
outside the image it is black.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable, Sequence

import networkx as nx
import numpy as np

from algt.device import select_device

__all__ = ["Predictor", "Prediction", "default_pose", "read_poses_csv", "prediction_to_json", "iter_predictions"]

Pose = tuple[float, float, float]  # x, y (input image px), heading (degrees clockwise from up)


@dataclass
class Prediction:
    """The successor graph predicted from one pose.

    Attributes:
        graph: aggregated successor graph; node ``pos`` float64 ``[x, y]`` input image px,
            ``score`` the best existence score of the paths through the node.
        paths: every query's path, ``(L, 2)`` input image px, in query order.
        scores: ``(Q,)`` existence probabilities of ``paths``.
        pose: ``(x, y, heading_deg)`` the prediction was made from (input image px).
        context: the ``(512, 512, 3)`` uint8 crop the model saw; ``roi_graph`` / ``roi_paths``:
            the same graph and paths in its ROI px (ego at (128, 255) facing up), for figures.
    """

    graph: nx.DiGraph
    paths: list[np.ndarray]
    scores: np.ndarray
    pose: Pose
    context: np.ndarray = field(repr=False)
    roi_graph: nx.DiGraph = field(repr=False)
    roi_paths: list[np.ndarray] = field(repr=False)


def default_pose(width: int, height: int) -> Pose:
    """The default pose of a ``width`` x ``height`` px image (module docstring)."""
    from algt.graph import ROI_SIZE

    return (width / 2, height / 2 + ROI_SIZE / 2 - 1, 0.0)


def _image_heading(heading_deg: float) -> float:
    """Degrees clockwise from up -> radians of ``atan2(dy, dx)`` in image axes (y down)."""
    return math.radians(heading_deg - 90.0)


def read_poses_csv(path: str | os.PathLike) -> dict[str, Pose]:
    """A CSV with the header ``image,x,y,heading`` (file name, input image px, degrees clockwise
    from up) -> ``{image name: pose}``. Raises ValueError naming the file and line."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: poses CSV not found")
    poses: dict[str, Pose] = {}
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if reader.fieldnames is None or not {"image", "x", "y", "heading"} <= set(reader.fieldnames):
            raise ValueError(f"{path}: expected the header 'image,x,y,heading', got {reader.fieldnames}")
        for row in reader:
            where = f"{path} line {reader.line_num}"
            try:
                pose = (float(row["x"]), float(row["y"]), float(row["heading"]))
            except (TypeError, ValueError):
                raise ValueError(f"{where}: x, y and heading must be numbers, got {row}") from None
            if not all(math.isfinite(v) for v in pose):
                raise ValueError(f"{where}: x, y and heading must be finite, got {pose}")
            name = Path(row["image"]).name
            if name in poses:
                raise ValueError(f"{where}: a second pose for {name} (one pose per image)")
            poses[name] = pose
    return poses


def _aerial(image, gsd: float | None):
    """A file or an RGB array -> :class:`algt.mapping.io.AerialImage` (arrays: 0.15 m/px)."""
    from algt.mapping.io import AerialImage, load_aerial_image

    if isinstance(image, (str, os.PathLike)):
        return load_aerial_image(image, gsd)
    rgb = np.asarray(image)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"expected an (H, W, 3) uint8 RGB array, got {rgb.shape} {rgb.dtype}")
    if gsd is not None:
        raise ValueError("gsd applies to image files; resample an array to 0.15 m/px first")
    return AerialImage(np.ascontiguousarray(rgb), 1.0, (rgb.shape[1], rgb.shape[0]))


class Predictor:
    """A trained model with its postprocess (see the module docstring for frames and poses).

    Args:
        model: the ALGT network (torch) or an :class:`algt.export.OnnxModel`.
        postprocess: :func:`algt.models.build_postprocess`'s.
        device: torch device of ``model``.
    """

    def __init__(self, model, postprocess: Callable, device="cpu"):
        import torch

        self.model, self.postprocess, self.device = model, postprocess, torch.device(device)

    @classmethod
    def from_checkpoint(cls, path: str | os.PathLike, device: str = "auto", p_min: float | None = None,
                        d_max: float | None = None) -> "Predictor":
        """A checkpoint of ``algt train`` (or an ONNX file of ``algt export``, run with
        onnxruntime on the CPU); ``device`` auto | cpu | cuda; ``p_min`` / ``d_max`` override
        the postprocess (score threshold, merge radius in px)."""
        from algt.inference import load_predictor

        device = select_device(device)
        model, postprocess, _ = load_predictor(str(path), device, p_min, d_max)
        return cls(model, postprocess, "cpu" if str(path).lower().endswith(".onnx") else device)

    # ------------------------------------------------------------------ successor graphs
    def predict(self, image, pose: Sequence[float] | None = None, gsd: float | None = None) -> Prediction:
        """The successor graph of ``image`` (array or file) from ``pose`` (default:
        :func:`default_pose`)."""
        return self.predict_many([image], [pose], gsd=gsd)[0]

    def predict_many(self, images: Sequence, poses: Sequence | None = None, gsd: float | None = None,
                     batch_size: int = 8) -> list[Prediction]:
        """:meth:`predict` of several images (``poses[i]`` None: the default), in batches."""
        poses = list(poses) if poses is not None else [None] * len(images)
        if len(poses) != len(images):
            raise ValueError(f"got {len(images)} images but {len(poses)} poses")
        out: list[Prediction] = []
        for start in range(0, len(images), max(1, batch_size)):
            chunk = [(_aerial(im, gsd), p) for im, p in zip(images[start:start + batch_size],
                                                             poses[start:start + batch_size])]
            out.extend(self._predict_batch(chunk))
        return out

    def _predict_batch(self, items: list) -> list[Prediction]:
        import cv2
        import torch

        from algt.data.extract import array_reader, ego_affine, warp_window
        from algt.engine import predict_batch
        from algt.graph import ROI_OFFSET
        from algt.mapping.geodata import source_pixels

        contexts, frames = [], []
        for image, pose in items:
            (w, h), (mw, mh) = image.source_size, image.rgb.shape[1::-1]
            x, y, heading = default_pose(w, h) if pose is None else (float(v) for v in pose)
            if not all(math.isfinite(v) for v in (x, y, heading)):
                raise ValueError(f"a pose must be finite numbers, got {pose}")
            mx, my = (x + 0.5) * mw / w - 0.5, (y + 0.5) * mh / h - 0.5  # input image px -> model px
            to_context = ego_affine(mx, my, _image_heading(heading))
            to_roi = to_context.copy()
            to_roi[:, 2] -= ROI_OFFSET
            contexts.append(warp_window(array_reader(image.rgb), to_context))
            frames.append((image, (x, y, heading), cv2.invertAffineTransform(to_roi)))
        batch = torch.from_numpy(np.stack(contexts)).permute(0, 3, 1, 2).float().div(255.0).to(self.device)
        with torch.no_grad():
            results = predict_batch(self.model, self.postprocess, batch)
        out = []
        for (image, pose, from_roi), context, result in zip(frames, contexts, results):
            roi_graph, roi_paths = result["graph"], list(result["points"])

            def to_input(xy):
                model_xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2) @ from_roi[:, :2].T + from_roi[:, 2]
                return source_pixels(image, model_xy)

            graph = roi_graph.copy()
            for n in graph.nodes:
                graph.nodes[n]["pos"] = to_input(roi_graph.nodes[n]["pos"][:2])[0]
            out.append(Prediction(graph, [to_input(p) for p in roi_paths], np.asarray(result["scores"]), pose,
                                  context, roi_graph, roi_paths))
        return out

    # ------------------------------------------------------------------ whole images
    def map(self, image, config=None, gsd: float | None = None,
            progress: Callable[[int, int], None] | None = None) -> nx.DiGraph:
        """The lane graph of a whole image (array or file): the model driven over it
        (:func:`algt.mapping.map_array`, ``config`` a :class:`algt.mapping.MapConfig`); node
        ``pos`` in input image px."""
        from algt.mapping import ModelDriver, map_array
        from algt.mapping.geodata import source_pixels

        aerial = _aerial(image, gsd)
        graph = map_array(aerial.rgb, ModelDriver(self.model, self.postprocess, self.device), config, progress)
        for n in graph.nodes:
            graph.nodes[n]["pos"] = source_pixels(aerial, graph.nodes[n]["pos"][:2])[0]
        return graph


def prediction_to_json(prediction: Prediction, image_name: str, image_size: tuple[int, int],
                       frame: dict | None = None) -> dict:
    """A :class:`Prediction` as JSON: pose, coordinate frame, graph (nodes, node scores, edges),
    every path with its score (best first) and the lanes (:func:`algt.mapping.geodata.lane_segments`:
    node indices, neighbours, length in metres, mean score)."""
    from algt.mapping.geodata import lane_segments
    from algt.mapping.io import MODEL_GSD

    g = prediction.graph
    index = {n: i for i, n in enumerate(g.nodes)}
    order = np.argsort(-np.asarray(prediction.scores), kind="stable")
    frame = {"kind": "image_pixels", "description": "pixels of the input image (x right, y down, pixel centres "
             "at integers); heading in degrees clockwise from up", **(frame or {})}
    lanes = lane_segments(prediction.roi_graph)  # lengths in model px (0.15 m/px)
    x, y, heading = prediction.pose
    return {
        "image": image_name, "image_size_px": [int(image_size[0]), int(image_size[1])],
        "pose": {"x": float(x), "y": float(y), "heading_deg": float(heading)}, "coordinate_frame": frame,
        "nodes": [[round(float(v), 3) for v in g.nodes[n]["pos"][:2]] for n in g.nodes],
        "node_scores": [round(float(g.nodes[n].get("score", float("nan"))), 6) for n in g.nodes],
        "edges": [[index[u], index[v]] for u, v in g.edges],
        "paths": [{"score": round(float(prediction.scores[i]), 6),
                   "points": np.round(prediction.paths[i], 3).tolist()} for i in order],
        "lanes": [{"id": lane.id, "nodes": [index[n] for n in lane.nodes], "predecessors": lane.predecessors,
                   "successors": lane.successors, "length_m": round(lane.length_px * MODEL_GSD, 3),
                   "mean_score": lane.mean_score} for lane in lanes],
    }


def iter_predictions(predictor: Predictor, images: Iterable[str | os.PathLike], poses: dict[str, Pose] | None,
                     gsd: float | None = None, batch_size: int = 8):
    """``(path, AerialImage, Prediction)`` for image files read ``batch_size`` at a time (memory
    bounded); ``poses``: ``{file name: pose}`` (every image needs one), or None for the default."""
    paths = [Path(p) for p in images]
    if poses is not None:
        missing = [p.name for p in paths if p.name not in poses]
        if missing:
            raise ValueError(f"no pose for {missing[0]} in the poses CSV ({len(missing)} image(s) without one)")
    for start in range(0, len(paths), max(1, batch_size)):
        chunk = paths[start:start + batch_size]
        aerials = [_aerial(p, gsd) for p in chunk]
        preds = predictor._predict_batch([(a, poses[p.name] if poses else None) for p, a in zip(chunk, aerials)])
        yield from zip(chunk, aerials, preds)
