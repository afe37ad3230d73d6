"""A synthetic Full-LGP benchmark: whole rendered worlds with their complete lane graphs.

Each tile is one world (:func:`algt.data.synthetic.world.build_world`, ``size`` px square,
0.15 m/px) rendered in a style preset, placed in its "city" (the style name) at a seeded offset
``(X, Y)`` in city pixels, with the benchmark's tile id ``city_i_X_Y``. Layout of ``OUT``:

* ``<tile_id>-rgb.png``: the aerial image (``size x size`` RGB);
* ``<tile_id>-graph.gpickle``: the complete GT lane graph of the image (the world's nodes inside
  it), node ``pos`` in *city* pixels (image pixel + offset), as the benchmark's Full-LGP
  annotations; written last (completion marker);
* ``annotations_full_lgp.pickle``: ``{city: {"eval": {tile_id: DiGraph}}}`` for
  ``algt evaluate --task full``;
* ``tiles.json``: per tile its id, city, offset, image file and size.

The same seed gives the same files; tiles already complete are skipped (a killed run resumes):
complete means the image's PNG chunks are whole (CRCs to the end of the file) at the tile's size
and the graph pickle reads, so a damaged or truncated file is written again.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import networkx as nx
import numpy as np

from algt.fileio import atomic_write, make_directory, png_bytes, remove_stale_temporaries
from algt.graph.io import load_graph_pickle, save_benchmark_pickle, save_graph_pickle
from algt.metrics.full import tile_id as make_tile_id
from algt.data.synthetic.render import render_world
from algt.data.synthetic.styles import STYLE_PRESETS, STYLES
from algt.data.synthetic.world import WORLD_SIZE_PX, build_world

__all__ = ["FullTile", "full_tile", "write_full_tiles", "read_manifest", "ANNOTATIONS_FILE", "MANIFEST_FILE"]

ANNOTATIONS_FILE = "annotations_full_lgp.pickle"
MANIFEST_FILE = "tiles.json"
_FULL_SPLIT = 2  # seed stream of the Full-LGP tiles (0, 1: the successor train / eval splits)
_CITY_EXTENT = 40000  # offsets are drawn in [0, 40000) city pixels
#: The largest tile written (px square): the benchmark's 5000 px tiles and twice that; the world
#: generator's memory grows with the area (docs/reliability.md).
MAX_TILE_SIZE = 10000


@dataclass
class FullTile:
    """One synthetic Full-LGP tile."""

    tile_id: str
    city: str
    offset: tuple[int, int]  # (X, Y) city pixels of the image's top-left corner
    rgb: np.ndarray  # (size, size, 3) uint8
    graph: nx.DiGraph  # complete GT lane graph, pos in city pixels


def _tile_entry(seed: int, index: int, size: int) -> dict:
    city = STYLES[(index + seed) % len(STYLES)]
    rng = np.random.default_rng(np.random.SeedSequence([seed, _FULL_SPLIT, index, 0]))
    x, y = (int(v) for v in rng.integers(0, _CITY_EXTENT, size=2))
    return {"tile_id": make_tile_id(city, index, x, y), "city": city, "x": x, "y": y,
            "image": f"{make_tile_id(city, index, x, y)}-rgb.png", "width": size, "height": size}


def full_tile(seed: int, index: int, size: int = WORLD_SIZE_PX) -> FullTile:
    """Build and render tile ``index`` of the benchmark with ``seed`` (deterministic)."""
    entry = _tile_entry(seed, index, size)
    rng = np.random.default_rng(np.random.SeedSequence([seed, _FULL_SPLIT, index, 1]))
    world = build_world(rng, size)
    rgb, _ = render_world(world, STYLE_PRESETS[entry["city"]], rng)
    offset = np.array([entry["x"], entry["y"]], dtype=np.float64)
    # the lanes run on past the image border: the tile's graph is the part inside the image
    graph = nx.DiGraph()
    for n, pos in world.lane_graph.nodes(data="pos"):
        if 0.0 <= pos[0] < size and 0.0 <= pos[1] < size:
            graph.add_node(n, pos=np.asarray(pos, dtype=np.float64) + offset)
    graph.add_edges_from((u, v) for u, v in world.lane_graph.edges() if u in graph and v in graph)
    graph = nx.convert_node_labels_to_integers(graph)
    return FullTile(entry["tile_id"], entry["city"], (entry["x"], entry["y"]), rgb, graph)


def _complete(image_path: Path, graph_path: Path, size: int) -> bool:
    """A tile written before (resume): the image decodes whole at ``size`` px and the graph reads;
    a damaged or truncated file makes the tile be written again."""
    from PIL import Image

    if not (image_path.is_file() and graph_path.is_file()):
        return False
    try:
        with Image.open(image_path) as im:
            if im.size != (size, size):
                return False
            im.verify()  # every chunk's CRC, to the end of the file (no decoding)
        load_graph_pickle(graph_path)
    except Exception:  # noqa: BLE001 -- any damage: rewrite it
        return False
    return True


def _write_tile(job: tuple[Path, int, int, int]) -> str:
    out_dir, seed, index, size = job
    entry = _tile_entry(seed, index, size)
    graph_path = out_dir / f"{entry['tile_id']}-graph.gpickle"
    if _complete(out_dir / entry["image"], graph_path, size):
        return entry["tile_id"]
    tile = full_tile(seed, index, size)
    atomic_write(out_dir / entry["image"], png_bytes(tile.rgb, out_dir / entry["image"]))
    save_graph_pickle(tile.graph, graph_path)
    return tile.tile_id


def write_full_tiles(out_dir: str | os.PathLike, tiles: int, seed: int, size: int = WORLD_SIZE_PX,
                     workers: int = 1, progress: bool = True) -> Path:
    """Write ``tiles`` tiles, ``annotations_full_lgp.pickle`` and ``tiles.json`` to ``out_dir``."""
    if tiles < 1:
        raise ValueError(f"--tiles must be >= 1, got {tiles}")
    if not 512 <= size <= MAX_TILE_SIZE:
        raise ValueError(f"--size must be in [512, {MAX_TILE_SIZE}] px (the model's context crop to twice the "
                         f"benchmark's 5000 px tile), got {size}")
    out_dir = Path(out_dir)
    make_directory(out_dir)
    remove_stale_temporaries(out_dir)  # what a killed writer left
    jobs = [(out_dir, seed, i, size) for i in range(tiles)]
    from rich.progress import Progress

    with Progress(disable=not progress) as bar:
        task = bar.add_task(f"synth full -> {out_dir}", total=tiles)
        if workers <= 1:
            for job in jobs:
                _write_tile(job)
                bar.advance(task)
        else:
            import multiprocessing

            with multiprocessing.get_context("fork").Pool(workers) as pool:
                for _ in pool.imap_unordered(_write_tile, jobs):
                    bar.advance(task)
    entries = [_tile_entry(seed, i, size) for i in range(tiles)]
    annotations: dict[str, dict] = {}
    for e in entries:
        graph = load_graph_pickle(out_dir / f"{e['tile_id']}-graph.gpickle")
        annotations.setdefault(e["city"], {"eval": {}})["eval"][e["tile_id"]] = graph
    save_benchmark_pickle(annotations, out_dir / ANNOTATIONS_FILE)
    atomic_write(out_dir / MANIFEST_FILE, json.dumps({"seed": seed, "tiles": entries}, indent=1))
    return out_dir


def read_manifest(out_dir: str | os.PathLike) -> list[dict]:
    """The tiles of a written benchmark (``tiles.json``), with a clear error when it is missing."""
    path = Path(out_dir) / MANIFEST_FILE
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no Full-LGP manifest (write one with 'algt synth --task full')")
    try:
        return json.loads(path.read_text())["tiles"]
    except (ValueError, KeyError) as exc:
        raise ValueError(f"{path}: not a Full-LGP manifest ({exc})") from None
