"""Mapping a big image tile by tile: bounded memory, resumable per tile, spread over processes.

:func:`map_tiled` plans the tiles (:mod:`.plan`), maps each tile's window read from the file
(:mod:`.reader`) with :func:`algt.mapping.map_array` (the per-image engine, unchanged), writes
each tile's graph to ``OUT/tiles/tile-NNNN.pkl`` (atomic: a killed run resumes with the tiles
already written and gives the same graph) and, once every tile is there, stitches them
(:mod:`.stitch`) and writes the outputs of :func:`algt.mapping.map_image` (Full-LGP pickle,
geodata, overlay, summary).

Under ``torchrun`` (``algt/distributed.py``: gloo on CPU, nccl on GPUs) rank ``r`` of ``n``
maps tiles ``r, r + n, r + 2n, ...``; a gather of every rank's tile list is the barrier after
which rank 0 stitches (the others return None). Every tile is mapped the same way whichever rank
maps it and the stitch reads the tiles in plan order, so any number of processes gives the graph
of one. Memory per process: one window (``(tile + 2 overlap)^2 x 3`` bytes plus the engine's
state of one tile) and, on rank 0 at the end, the stitched graph.
"""

from __future__ import annotations

import contextlib
import json
import os
import pickle
import resource
import time
from dataclasses import asdict, replace
from pathlib import Path

import networkx as nx
import numpy as np
from rich.progress import Progress

from algt import distributed
from algt.fileio import atomic_write, check_output_path, directory_lock, make_directory, remove_stale_temporaries
from algt.graph.io import safe_load_pickle
from algt.mapping.drive import MapConfig, OracleDriver
from algt.mapping.geodata import write_geodata
from algt.mapping.io import MODEL_GSD, write_full_lgp, write_overlay
from algt.mapping.pipeline import OUTPUT_FILES, input_fingerprints, default_tile_id, map_array
from algt.mapping.tiling.plan import DEFAULT_OVERLAP, DEFAULT_TILE_SIZE, Tile, TilePlan, plan_tiles
from algt.mapping.tiling.reader import WindowedImage, model_size
from algt.mapping.tiling.stitch import TileGraph, stitch_tiles
from algt.metrics.full import parse_tile_id

__all__ = ["map_tiled", "needs_tiling", "TileDrivers", "TILES_DIR", "AUTO_TILING_ABOVE_PX"]

TILES_DIR = "tiles"  # OUT/tiles: plan.json and one graph per tile
AUTO_TILING_ABOVE_PX = 4096  # model px: a longer side is mapped in tiles without --tile-size
TILE_FILE_VERSION = 1


def needs_tiling(image_path: str | os.PathLike, gsd: float | None = None, tile_size: int | None = None) -> bool:
    """Whether ``algt map`` maps ``image_path`` in tiles: ``tile_size`` > 0 asks for it, else
    (None or 0) an image longer than :data:`AUTO_TILING_ABOVE_PX` model px on a side is tiled."""
    if tile_size:
        return True
    return max(model_size(image_path, gsd)) > AUTO_TILING_ABOVE_PX


class TileDrivers:
    """The driver of each tile: a model driver is the same everywhere; the oracle's GT is cut
    to the tile's window (in window px), as the oracle of an image of that window would have it."""

    def __init__(self, driver):
        self.driver = driver
        self.oracle = isinstance(driver, OracleDriver)
        if self.oracle:
            self.nodes = list(driver.gt.nodes)
            self.xy = np.array([driver.gt.nodes[n]["pos"][:2] for n in self.nodes], dtype=np.float64).reshape(-1, 2)

    def for_window(self, window: tuple[int, int, int, int]):
        """The driver of ``window``; None when the oracle has no lane there (nothing to map)."""
        if not self.oracle:
            return self.driver
        x0, y0, x1, y1 = window
        inside = np.all((self.xy >= (x0, y0)) & (self.xy < (x1, y1)), axis=1)
        gt = nx.DiGraph()
        for i in np.flatnonzero(inside):
            gt.add_node(self.nodes[i], pos=self.xy[i] - (x0, y0))
        gt.add_edges_from((u, v) for u, v in self.driver.gt.subgraph(gt.nodes).edges)
        if gt.number_of_edges() == 0:
            return None
        return OracleDriver(gt, snap_radius=self.driver.snap_radius, max_angle=self.driver.max_angle)


def _tile_path(out_dir: Path, tile: Tile) -> Path:
    return out_dir / TILES_DIR / f"tile-{tile.index:04d}.pkl"


def _load_tile(path: Path, identity: dict, tile: Tile) -> tuple[TileGraph, float] | None:
    """The saved graph of ``tile`` and the seconds it took to map, None when not written yet; a
    file of another run is an error."""
    if not path.is_file():
        return None
    state = safe_load_pickle(path)
    if not isinstance(state, dict) or state.get("version") != TILE_FILE_VERSION:
        raise ValueError(f"{path}: not an algt map tile (delete it to map the tile again)")
    if state["identity"] != identity or tuple(state["window"]) != tile.window:
        raise ValueError(f"{path}: a tile of a run with other inputs or settings; use another --out "
                         "or delete its tiles/ to start afresh")
    graph = TileGraph(np.asarray(state["pos"], dtype=np.float64), np.asarray(state["edges"], dtype=np.int64))
    return graph, float(state["seconds"])


def _map_tile(image: WindowedImage, tile: Tile, drivers: TileDrivers, config: MapConfig) -> tuple[TileGraph, float]:
    t0 = time.perf_counter()
    driver = drivers.for_window(tile.window)
    if driver is None:
        graph = TileGraph(np.zeros((0, 2)), np.zeros((0, 2), dtype=np.int64))
    else:
        graph = TileGraph.from_networkx(map_array(image.read(tile.window), driver, config), tile.window[:2])
    return graph, time.perf_counter() - t0


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # Linux: kB


def map_tiled(image_path: str | os.PathLike, out_dir: str | os.PathLike, driver, *, gsd: float | None = None,
              tile: str | None = None, split: str = "eval", config: MapConfig | None = None,
              identity: dict | None = None, gt_overlay: nx.DiGraph | None = None,
              tile_size: int = DEFAULT_TILE_SIZE, overlap: int = DEFAULT_OVERLAP,
              progress: bool = True) -> dict | None:
    """Map one image in tiles; returns the summary on rank 0 (also ``summary.json``), None on the
    other ranks. Arguments as :func:`algt.mapping.map_image`, plus ``tile_size`` (core px) and
    ``overlap`` (px each side); node positions are model px of the whole image (plus the tile id's
    offset in the Full-LGP pickle)."""
    out_dir = Path(out_dir)
    t0 = time.perf_counter()
    distributed.init_distributed("cpu")  # no-op when the command joined already or without torchrun
    rank, world = distributed.rank(), distributed.world_size()
    with WindowedImage(image_path, gsd) as image, contextlib.ExitStack() as lock:  # a bad image fails first
        plan = plan_tiles(image.width, image.height, tile_size, overlap)
        tile = tile or default_tile_id(image_path)
        city, _, ox, oy = parse_tile_id(tile)
        config = config or MapConfig()
        if config.merge_radius is None:  # resolved as the engine does, so that the identity is explicit
            config = replace(config, merge_radius=float(getattr(driver, "default_merge_radius", 6.0)))
        ident = {"image": str(Path(image_path).resolve()), "size": [image.width, image.height], "tile": tile,
                 "tile_size": plan.tile_size, "overlap": plan.overlap, "config": asdict(config), **(identity or {}),
                 **input_fingerprints(image_path, identity or {})}  # the same bytes, not only the same paths
        ident = json.loads(json.dumps(ident))  # as plan.json stores it (lists, not tuples)
        inputs = [image_path, (identity or {}).get("checkpoint"), (identity or {}).get("gt")]
        for name in OUTPUT_FILES.values():
            check_output_path(out_dir / name, inputs)  # before any work, as map_image
        if rank == 0:  # one run per output directory (rank 0 holds the lock; the others wait for its plan)
            make_directory(out_dir)
            lock.enter_context(directory_lock(out_dir))
        tiles_dir = make_directory(out_dir / TILES_DIR)
        plan_path = tiles_dir / "plan.json"
        if plan_path.is_file() and json.loads(plan_path.read_text()).get("identity") != ident:
            raise ValueError(f"{plan_path}: a run with other inputs or settings; use another --out "
                             "or delete its tiles/ to start afresh")
        if rank == 0:
            remove_stale_temporaries(tiles_dir)  # what a killed writer left (before any rank writes)
            atomic_write(plan_path, json.dumps({"identity": ident, "grid": plan.grid,
                                                "tiles": [asdict(t) for t in plan.tiles]}, indent=1))
        distributed.barrier()
        drivers = TileDrivers(driver)
        mine = plan.tiles[rank::world]
        done = {"rank": rank, "tiles": [], "resumed": [], "seconds": 0.0}
        with Progress(disable=not progress or rank != 0, transient=True) as bar:
            task = bar.add_task(f"map {plan.grid[0]}x{plan.grid[1]} tiles", total=len(mine))
            for t in mine:
                path = _tile_path(out_dir, t)
                if _load_tile(path, ident, t) is not None:
                    done["resumed"].append(t.index)
                else:
                    graph, seconds = _map_tile(image, t, drivers, config)
                    state = {"version": TILE_FILE_VERSION, "identity": ident, "tile": t.index,
                             "window": list(t.window), "pos": graph.pos, "edges": graph.edges,
                             "seconds": seconds, "rank": rank}
                    atomic_write(path, pickle.dumps(state, protocol=4))
                    done["tiles"].append(t.index)
                    done["seconds"] += seconds
                bar.advance(task)
        usage = resource.getrusage(resource.RUSAGE_SELF)
        done["cpu_seconds"] = round(usage.ru_utime + usage.ru_stime, 3)  # this process so far, imports included
        done["peak_rss_mb"] = round(_peak_rss_mb(), 1)
        ranks = distributed.all_gather_object(done)  # the barrier: every tile is written
        if rank != 0:
            _leave_process_group()
            return None
        try:
            return _stitch_and_write(out_dir, image, plan, ident, ranks, tile, city, split, (ox, oy), config,
                                     identity, gt_overlay, t0)
        finally:
            _leave_process_group()


def _leave_process_group() -> None:
    """Wait for rank 0's stitch, then end the process group: a process that exits with its gloo
    group alive can abort ("terminate called without an active exception")."""
    distributed.barrier()
    distributed.cleanup()


def _stitch_and_write(out_dir: Path, image: WindowedImage, plan: TilePlan, ident: dict, ranks: list, tile: str,
                      city: str, split: str, offset: tuple[int, int], config: MapConfig, identity: dict | None,
                      gt_overlay: nx.DiGraph | None, t0: float) -> dict:
    """Rank 0: stitch the tiles written by every rank, write the outputs and the summary."""
    ox, oy = offset
    graphs, tile_seconds = [], {}
    for t in plan.tiles:
        saved = _load_tile(_tile_path(out_dir, t), ident, t)
        if saved is None:
            raise RuntimeError(f"{_tile_path(out_dir, t)}: tile {t.index} was not written by its rank")
        graphs.append(saved[0])
        tile_seconds[t.index] = saved[1]
    graph_img, stats = stitch_tiles(plan, graphs)
    del graphs
    graph_city = nx.DiGraph()
    for n, pos in graph_img.nodes(data="pos"):
        graph_city.add_node(n, pos=pos + np.array([ox, oy], dtype=np.float64))
    graph_city.add_edges_from(graph_img.edges)
    write_full_lgp(out_dir / OUTPUT_FILES["full_lgp"], graph_city, city, split, tile)
    del graph_city
    geodata = _write_geodata(out_dir, graph_img, image)
    _write_overlay(out_dir / OUTPUT_FILES["overlay"], image, graph_img, gt_overlay)
    summary = {
        "image": str(image.path), "tile_id": tile, "city": city, "split": split,
        "image_size_px": [int(v) for v in image.info.source_size], "model_size_px": [image.width, image.height],
        "gsd_m_per_px": image.info.scale * MODEL_GSD, "georeferenced": image.info.transform is not None,
        "crs": image.info.crs, "coordinate_frame": geodata.get("coordinate_frame"),
        "area_km2": image.width * image.height * MODEL_GSD ** 2 / 1e6,
        "tiling": {"tile_size": plan.tile_size, "overlap": plan.overlap, "grid": list(plan.grid),
                   "tiles": len(plan.tiles), "ranks": len(ranks),
                   "tiles_resumed": sum(len(r["resumed"]) for r in ranks), "per_rank": ranks,
                   "tile_seconds": [round(tile_seconds[t.index], 3) for t in plan.tiles], "stitch": asdict(stats)},
        "complete": True, "resumed": any(r["resumed"] for r in ranks),
        "nodes": graph_img.number_of_nodes(), "edges": graph_img.number_of_edges(),
        "drive_seconds": round(sum(tile_seconds.values()), 3),
        "seconds_this_call": round(time.perf_counter() - t0, 3), "peak_rss_mb": round(_peak_rss_mb(), 1),
        "config": asdict(config), **(identity or {}),
        "outputs": {**{k: v for k, v in OUTPUT_FILES.items() if k != "state"}, **geodata.get("files", {}),
                    "tiles": TILES_DIR},
    }
    atomic_write(out_dir / OUTPUT_FILES["summary"], json.dumps(summary, indent=1))
    return summary


def _write_geodata(out_dir: Path, graph: nx.DiGraph, image: WindowedImage) -> dict:
    """The geodata files of :func:`algt.mapping.map_image` (``image.info`` carries the georeference)."""
    return write_geodata(out_dir, graph, image.info)


def _write_overlay(path: Path, image: WindowedImage, graph: nx.DiGraph, gt: nx.DiGraph | None,
                   max_side: int = 2400) -> None:
    """The overlay of :func:`algt.mapping.io.write_overlay` on a decimated read of the image."""
    thumb, scale = image.thumbnail(max_side)

    def scaled(g: nx.DiGraph | None) -> nx.DiGraph | None:
        if g is None:
            return None
        out = nx.DiGraph()
        for n, pos in g.nodes(data="pos"):
            out.add_node(n, pos=(np.asarray(pos[:2], dtype=np.float64) + 0.5) * scale - 0.5)
        out.add_edges_from(g.edges)
        return out

    write_overlay(path, thumb, scaled(graph), gt=scaled(gt), max_side=max_side)
