"""The ``algt map`` pipeline: one image in, the lane graph and its files out.

:func:`map_image` reads and resamples the image (:mod:`.io`), drives a
:class:`~algt.mapping.drive.ModelDriver` or :class:`~algt.mapping.drive.OracleDriver` over it
(:class:`~algt.mapping.drive.MapRun`, resumable) and writes the Full-LGP pickle, GeoPackage /
GeoJSON, PNG overlay and JSON summary; :func:`map_array` is the same run in memory;
:func:`score_map` adds the Full-LGP metrics against a GT to a run's summary.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
from pathlib import Path
from typing import Callable

import networkx as nx
import numpy as np

from algt.fileio import (atomic_write, check_output_path, directory_lock, file_fingerprint, make_directory,
                         remove_stale_temporaries)
from algt.graph import ROI_SIZE
from algt.graph.io import load_benchmark_pickle
from algt.mapping.drive import MapConfig, MapRun, seed_poses
from algt.mapping.geodata import write_geodata
from algt.mapping.io import MODEL_GSD, load_aerial_image, write_full_lgp, write_overlay
from algt.metrics import graph_arrays
from algt.metrics.apls import apls
from algt.metrics.full import evaluate_full_arrays, parse_tile_id, prepare_full_lgp

__all__ = ["OUTPUT_FILES", "ORACLE_SEEDING", "default_tile_id", "input_fingerprints", "map_config", "map_image", "map_array", "score_map"]

OUTPUT_FILES = {"full_lgp": "full_lgp.pickle", "overlay": "overlay.png",
                "summary": "summary.json", "state": "map-state.pkl"}


ORACLE_SEEDING = "grid"  # the oracle predicts nothing off the lanes: every grid pose may seed


def map_config(oracle: bool = False, **settings) -> MapConfig:
    """The :class:`MapConfig` of ``settings`` (a value None: MapConfig's default); a run driven by
    the oracle seeds with :data:`ORACLE_SEEDING` unless ``seeding`` is given."""
    given = {name: value for name, value in settings.items() if value is not None}
    if oracle:
        given.setdefault("seeding", ORACLE_SEEDING)
    return MapConfig(**given)


def default_tile_id(image_path: str | os.PathLike) -> str:
    """The tile id of an image: its name when it is one (``city_i_X_Y[-rgb].png``), else
    ``map_0_0_0`` (offset 0: graph coordinates are image pixels)."""
    stem = Path(image_path).stem
    for candidate in (stem, stem[:-4] if stem.endswith("-rgb") else None):
        if candidate:
            try:
                parse_tile_id(candidate)
                return candidate
            except ValueError:
                pass
    return "map_0_0_0"


def map_image(image_path: str | os.PathLike, out_dir: str | os.PathLike, driver, *, gsd: float | None = None,
              tile: str | None = None, split: str = "eval", config: MapConfig | None = None,
              identity: dict | None = None, gt_overlay: nx.DiGraph | None = None,
              progress: Callable[[int, int], None] | None = None) -> dict:
    """Map one image; returns the summary (also written to ``summary.json``).

    Args:
        image_path: PNG/JPEG/TIFF (GeoTIFF with rasterio); ``gsd`` m/px of a plain image.
        out_dir: output directory; its ``map-state.pkl`` resumes an interrupted run.
        driver: :class:`ModelDriver` or :class:`OracleDriver` (or anything with ``predict``).
        tile: Full-LGP tile id ``city_i_X_Y`` (default :func:`default_tile_id`); node positions in
            the pickle are image pixels at 0.15 m/px plus the tile offset (city pixels).
        identity: what a resumed state must match (checkpoint, driver kind, ...).
        gt_overlay: a GT graph in image pixels to draw under the prediction.
    """
    out_dir = Path(out_dir)
    image = load_aerial_image(image_path, gsd)  # a bad image fails before anything is written
    _check_before_work(image_path, image, out_dir, config or MapConfig(), identity or {}, gt_overlay,
                       tile or default_tile_id(image_path))
    with directory_lock(out_dir):  # a second run into out_dir is refused until this one ends
        make_directory(out_dir)
        remove_stale_temporaries(out_dir)  # what a killed writer left
        tile = tile or default_tile_id(image_path)
        city, _, ox, oy = parse_tile_id(tile)
        config = config or MapConfig()
        ident = {"image": str(Path(image_path).resolve()), "size": list(image.rgb.shape[:2]), "tile": tile,
                 **(identity or {}), **input_fingerprints(image_path, identity or {})}
        t0 = time.perf_counter()
        run = MapRun(image.rgb, driver, config, out_dir / OUTPUT_FILES["state"], ident)
        config = run.config  # with the driver's defaults filled in
        run.run(progress)
        graph_img = run.lane_graph()
        graph_city = nx.relabel_nodes(graph_img, {}, copy=True)
        for _, data in graph_city.nodes(data=True):
            data["pos"] = data["pos"] + np.array([ox, oy], dtype=np.float64)
        write_full_lgp(out_dir / OUTPUT_FILES["full_lgp"], graph_city, city, split, tile)
        geodata = write_geodata(out_dir, graph_img, image)  # graph.gpkg, and graph.geojson when georeferenced
        write_overlay(out_dir / OUTPUT_FILES["overlay"], image.rgb, graph_img, gt=gt_overlay)
        summary = {
            "image": str(image_path), "tile_id": tile, "city": city, "split": split,
            "image_size_px": [int(image.source_size[0]), int(image.source_size[1])],
            "model_size_px": [int(image.rgb.shape[1]), int(image.rgb.shape[0])],
            "gsd_m_per_px": image.scale * MODEL_GSD, "georeferenced": image.transform is not None, "crs": image.crs,
            "coordinate_frame": geodata["coordinate_frame"],
            "seeding": config.seeding, "candidates_voted": run.voted, "seeds": len(run.seeds),
            "lane_masks": bool(run.support is not None and run.support.has_lanes),  # the lane probability gated the run
            "poses_driven": len(run.driven), "poses_left": len(run.queue) + len(run.candidates),
            "complete": not run.queue and not run.candidates,
            "nodes": graph_img.number_of_nodes(), "edges": graph_img.number_of_edges(),
            "drive_seconds": round(run.elapsed, 3), "seconds_this_call": round(time.perf_counter() - t0, 3),
            "resumed": run.resumed, "config": dataclasses.asdict(config), **(identity or {}),
            "outputs": {**{k: v for k, v in OUTPUT_FILES.items() if k != "state"}, **geodata["files"]},
        }
        atomic_write(out_dir / OUTPUT_FILES["summary"], json.dumps(summary, indent=1))
        return summary


def input_fingerprints(image_path, identity: dict) -> dict:
    """The content of the image and of the files named in ``identity`` (checkpoint, GT): a state
    resumes only from the same bytes, not merely the same paths."""
    files = {"image": image_path, **{k: identity[k] for k in ("checkpoint", "gt") if identity.get(k)}}
    return {f"{k}_content": file_fingerprint(v) for k, v in files.items()}


def _check_before_work(image_path, image, out_dir: Path, config: MapConfig, identity: dict,
                       gt_overlay: nx.DiGraph | None, tile: str) -> None:
    """What would fail or come out empty only after the work: an image too small for one seed
    pose, a tile offset or GT (image px) beyond the +-2^31 px any evaluator can draw, a GT with
    no node inside the image, an output path that is a directory, a device or one of the inputs."""
    h, w = image.rgb.shape[:2]
    _, _, ox, oy = parse_tile_id(tile)
    if max(abs(ox), abs(oy)) + max(w, h) >= 2 ** 31:
        raise ValueError(f"tile id {tile}: its offset ({ox}, {oy}) puts the graph beyond +-2^31 px, which no "
                         "evaluator can draw (the Full-LGP offsets are city pixels, a few 10^4)")
    if min(w, h) < ROI_SIZE or not seed_poses(w, h, config.seed_spacing, config.seed_headings, config.margin):
        need = max(ROI_SIZE, 2 * config.margin + config.seed_spacing / 2)  # one ROI; the first grid pose
        raise ValueError(f"{image_path}: {w}x{h} px at {MODEL_GSD} m/px is too small to map: it needs at least "
                         f"{need:g} px on each side (one {ROI_SIZE} px ROI, the area one prediction covers, "
                         "and a seed pose)")
    if gt_overlay is not None and gt_overlay.number_of_nodes():
        xy = graph_arrays(gt_overlay, str(identity.get("gt", "the GT"))).pos  # finite, within +-2^31 px
        if not ((xy >= 0) & (xy < [w, h])).all(axis=1).any():
            raise ValueError(f"{identity.get('gt', 'the GT')}: none of its {len(xy)} nodes lies inside the "
                             f"{w}x{h} px image of this tile: a wrong tile id (--tile-id) or GT file?")
    inputs = [image_path, identity.get("checkpoint"), identity.get("gt")]
    for name in OUTPUT_FILES.values():
        check_output_path(out_dir / name, inputs)


def map_array(rgb: np.ndarray, driver, config: MapConfig | None = None,
              progress: Callable[[int, int], None] | None = None) -> nx.DiGraph:
    """The lane graph of one image held in memory, nothing written.

    Args:
        rgb: ``(H, W, 3)`` uint8 RGB at the model's 0.15 m/px.
        driver: :class:`ModelDriver` or :class:`OracleDriver`.
    Returns:
        a DiGraph whose nodes carry ``pos`` (float64 ``[x, y]``, image pixels).
    """
    run = MapRun(np.ascontiguousarray(rgb), driver, config or MapConfig())
    run.run(progress)
    return run.lane_graph()


def score_map(out_dir: str | os.PathLike, gt: nx.DiGraph) -> dict:
    """The Full-LGP metrics of the map written to ``out_dir`` (by :func:`map_image` or
    :func:`~algt.mapping.tiling.map_tiled`) against ``gt``, its tile's GT graph in city pixels.

    Adds ``apls_all_edges`` (APLS searching every edge: the official search fails on targets of
    more than 1000 nodes) and stores the metrics in the run's ``summary.json`` as ``full_lgp_metrics``.
    """
    out_dir = Path(out_dir)
    summary = json.loads((out_dir / OUTPUT_FILES["summary"]).read_text())
    city, split, tile = summary["city"], summary["split"], summary["tile_id"]
    pred = load_benchmark_pickle(out_dir / OUTPUT_FILES["full_lgp"])
    g, p = graph_arrays(gt, "GT"), graph_arrays(pred[city][split][tile], "map")
    metrics = evaluate_full_arrays(g, p, tile)
    metrics["apls_all_edges"] = apls(*prepare_full_lgp(g, p, tile), search="all")
    summary["full_lgp_metrics"] = metrics
    atomic_write(out_dir / OUTPUT_FILES["summary"], json.dumps(summary, indent=1))
    return metrics
