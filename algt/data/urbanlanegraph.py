"""UrbanLaneGraph successor-LGP samples from the raw dataset, with bounded memory.

The raw layout (as distributed), for one city::

    <root>/<city>/<city>.png               whole-city RGB aerial image (0.15 m/px)
    <root>/<city>/<city>_centerlines.png   lane centre lines (nonzero = centre line)
    <root>/<city>/<city>_drivable.png      128 = lane, 255 = parking, 0 = not drivable
    <root>/<city>/<city>_direction.png     (not used for successor LGP)
    <root>/<city>/<city>_intersections.png (not used for successor LGP)
    <root>/<city>/tiles/{train,eval}/<city>_<n>_<xoff>_<yoff>.gpickle
                                           lane graph of a 5000x5000 px tile, node ``pos`` in
                                           global city pixels (x right, y down)
    <root>/<city>/tiles/test/*.gpickle     the test tiles, where present: the public release
                                           withholds them (they score the benchmark's leaderboard)

Sample generation follows the benchmark's own successor-LGP preparation: a walk starts at every
node with in-degree 0 of a tile graph and follows random successors (at most 5000 steps); its
last 50 nodes are dropped; a sample is attempted at every second walk node, with the ego on that
node heading along its outgoing edge plus pose noise (:func:`algt.data.extract.noisy_pose`). The
crop, targets, rejection rules and file set are those of :func:`algt.data.extract.extract_sample`.

Differences from the original script, all deliberate:

* seeded and reproducible: every walk and every pose has its own random stream derived from
  ``(seed, tile, walk, step)``, so results depend neither on worker scheduling nor on which
  samples a resumed run skips;
* sample ids ``<tile>_<walk:03d>_<step:03d>`` count *attempts* along the walk (step = walk node
  index / 2), not written samples, so an id never changes when another sample is rejected;
* a walk that revisits a node ends there (lane graphs may contain cycles);
* the share of samples without a split node is capped per tile by
  :class:`algt.data.extract.SplitQuota` (hence at most that share overall);
* bounded memory: each city PNG is decoded once, streaming, into an uncompressed ``.npy`` cache
  on disk and windows are read from it row by row (:mod:`algt.data.rasters`), so
  no process ever holds a whole city image.
"""

from __future__ import annotations

import os
import re
import zlib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Hashable

import networkx as nx
import numpy as np

from algt.data.rasters import DiskRaster, cached_raster
from algt.data.extract import SampleRejected, SplitQuota, extract_sample, noisy_pose
from algt.data.sample import FILE_KINDS, sample_exists, write_annotations, write_sample
from algt.fileio import remove_stale_temporaries
from algt.graph.io import GraphFileError, load_benchmark_pickle, load_graph_pickle, node_positions

__all__ = [
    "CITIES",
    "SPLITS",
    "WALK_LENGTH_MAX",
    "SKIP_LAST_NODES",
    "city_files",
    "random_walk",
    "walk_attempts",
    "TilePlan",
    "plan_tile",
    "PrepareStats",
    "prepare_tile",
    "prepare_city",
]

CITIES = ("austin", "detroit", "miami", "paloalto", "pittsburgh", "washington")
SPLITS = ("train", "eval", "test")
ANNOTATED_SPLITS = ("eval", "test")  # splits whose prepared directory gets an annotations.pickle
WALK_LENGTH_MAX = 5000  # random-walk steps
SKIP_LAST_NODES = 50  # dropped at the end of each walk (their successor tree leaves the tile)
ATTEMPT_EVERY = 2  # a sample is attempted at every second walk node
NO_SPLIT_SHARE = 0.12  # at most this share of samples without a split node (real data)
MIN_NODES = 10

_CITY_ROLES = {"rgb": "{city}.png", "centerlines": "{city}_centerlines.png", "drivable": "{city}_drivable.png"}


# ----------------------------------------------------------------------------- city rasters

def city_files(root: str | os.PathLike, city: str) -> dict[str, Path]:
    """Paths of the city images used for successor LGP; a missing one raises FileNotFoundError."""
    city_dir = Path(root) / city
    if not city_dir.is_dir():
        raise FileNotFoundError(f"{city_dir}: no such city directory (expected <root>/<city>/)")
    files = {role: city_dir / name.format(city=city) for role, name in _CITY_ROLES.items()}
    for role, path in files.items():
        if not path.is_file():
            raise FileNotFoundError(f"{path}: missing city {role} image")
    return files


def _rng(seed: int, tile_id: str, *key: int) -> np.random.Generator:
    return np.random.default_rng([seed, zlib.crc32(tile_id.encode()), *key])


def random_walk(graph: nx.DiGraph, start: Hashable, rng: np.random.Generator,
                max_steps: int = WALK_LENGTH_MAX) -> tuple[list, bool]:
    """Follow random successors from ``start`` for at most ``max_steps`` steps.

    Returns ``(nodes, looped)``; the walk ends at a dead end, after ``max_steps`` steps, or just
    before it would revisit a node (``looped`` is then True).
    """
    walk, seen, node = [start], {start}, start
    for _ in range(max_steps):
        successors = list(graph.successors(node))
        if not successors:
            break
        node = successors[int(rng.integers(len(successors)))]
        if node in seen:
            return walk, True
        walk.append(node)
        seen.add(node)
    return walk, False


def walk_attempts(walk: list) -> list[tuple[int, Hashable]]:
    """``(step, node)`` of the sample attempts along a walk: every second node once the last
    :data:`SKIP_LAST_NODES` are dropped, each with an outgoing walk edge; step = index / 2."""
    kept = walk[:-SKIP_LAST_NODES] if len(walk) > SKIP_LAST_NODES else []
    return [(t // ATTEMPT_EVERY, kept[t]) for t in range(0, len(kept) - 1, ATTEMPT_EVERY)]


@dataclass
class TilePlan:
    """The sample attempts of one tile: ``attempts`` = [(walk_no, step, node)] in order."""

    path: Path
    tile_id: str
    attempts: list[tuple[int, int, Hashable]] = field(default_factory=list)
    walks: int = 0
    looped_walks: int = 0
    skip_reason: str | None = None  # why the tile is not used (a category, counted in the summary)
    skip_detail: str = ""


def load_tile(path: Path) -> nx.DiGraph:
    """A tile graph with float64 ``pos``; raise GraphFileError/ValueError naming the file."""
    graph = load_graph_pickle(path)
    if not graph.is_directed():
        raise GraphFileError(f"{path}: expected a directed lane graph, got {type(graph).__name__}")
    for node, pos in node_positions(graph, source=str(path)).items():
        graph.nodes[node]["pos"] = pos
    return graph


def plan_tile(path: str | os.PathLike, seed: int) -> TilePlan:
    """Walk one tile graph (no images needed); a tile that cannot be used gets ``skip_reason``."""
    path = Path(path)
    plan = TilePlan(path=path, tile_id=path.stem)
    try:
        graph = load_tile(path)
    except (GraphFileError, ValueError) as exc:
        plan.skip_reason, plan.skip_detail = "unreadable tile graph", str(exc)
        return plan
    if graph.number_of_nodes() == 0:
        plan.skip_reason = "tile graph has no nodes"
        return plan
    starts = [n for n in graph.nodes if graph.in_degree(n) == 0]
    if not starts:
        plan.skip_reason = "tile graph has no start node (in-degree 0), only cycles"
        return plan
    for walk_no, start in enumerate(starts):
        walk, looped = random_walk(graph, start, _rng(seed, plan.tile_id, 0, walk_no))
        plan.walks += 1
        plan.looped_walks += looped
        plan.attempts += [(walk_no, step, node) for step, node in walk_attempts(walk)]
    return plan


# ----------------------------------------------------------------------------- samples

@dataclass
class PrepareStats:
    """Counts of one run (summed over tiles)."""

    tiles: int = 0
    walks: int = 0
    looped_walks: int = 0
    attempts: int = 0
    written: int = 0
    existing: int = 0
    rejected: Counter = field(default_factory=Counter)
    skipped_tiles: Counter = field(default_factory=Counter)
    sample_ids: list[str] = field(default_factory=list)  # written or existing, in plan order

    def add(self, other: "PrepareStats") -> None:
        for name in ("tiles", "walks", "looped_walks", "attempts", "written", "existing"):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.rejected.update(other.rejected)
        self.skipped_tiles.update(other.skipped_tiles)
        self.sample_ids += other.sample_ids


def _reason_key(reason: str) -> str:
    return re.sub(r"\d+", "N", reason)


def _graph_file(out_dir: str | os.PathLike, sid: str) -> Path:
    return Path(out_dir) / f"{sid}-{FILE_KINDS['graph']}"


def _existing_graph(out_dir: str | os.PathLike, sid: str) -> nx.DiGraph | None:
    """The graph of a complete sample already in ``out_dir``; None if absent or unreadable (redone)."""
    if not sample_exists(out_dir, sid):
        return None
    try:
        return load_graph_pickle(_graph_file(out_dir, sid))
    except GraphFileError:
        return None


def sample_id(tile_id: str, walk_no: int, step: int) -> str:
    return f"{tile_id}_{walk_no:03d}_{step:03d}"


def prepare_tile(plan: TilePlan, rasters: dict[str, DiskRaster], out_dir: str | os.PathLike, seed: int,
                 on_attempt: Callable[[], None] | None = None) -> PrepareStats:
    """Write the samples of one planned tile; complete samples already in ``out_dir`` are kept.

    Existing samples still pass through the tile's :class:`SplitQuota` (from their graph file),
    so a resumed run makes exactly the decisions of an uninterrupted one.
    """
    stats = PrepareStats(tiles=1, walks=plan.walks, looped_walks=plan.looped_walks)
    graph = load_tile(plan.path)
    quota = SplitQuota(NO_SPLIT_SHARE)
    rgb, drivable, centerlines = (rasters["rgb"].rgb_reader(), rasters["drivable"].gray_reader(),
                                  rasters["centerlines"].gray_reader())
    for walk_no, step, node in plan.attempts:
        stats.attempts += 1
        sid = sample_id(plan.tile_id, walk_no, step)
        existing = _existing_graph(out_dir, sid)
        if existing is not None:
            quota.accept(existing)
            stats.existing += 1
            stats.sample_ids.append(sid)
        else:
            pose = noisy_pose(graph, node, _rng(seed, plan.tile_id, 1, walk_no, step))
            try:
                sample = extract_sample(sid, graph, node, pose, rgb, drivable, centerlines, MIN_NODES)
            except SampleRejected as exc:
                stats.rejected[_reason_key(str(exc))] += 1
            else:
                if not quota.accept(sample.graph):
                    stats.rejected[f"no split node (share capped at {NO_SPLIT_SHARE:.0%})"] += 1
                else:
                    write_sample(out_dir, sample)
                    stats.written += 1
                    stats.sample_ids.append(sid)
        if on_attempt is not None:
            on_attempt()
    return stats


def _cap_plans(plans: list[TilePlan], max_samples: int | None) -> None:
    """Keep at most ``max_samples`` attempts, spread evenly over the city (as the original)."""
    total = sum(len(p.attempts) for p in plans)
    if max_samples is None or total <= max_samples:
        return
    keep = set(np.unique(np.round(np.linspace(0, total - 1, max_samples)).astype(int)).tolist())
    index = 0
    for plan in plans:
        kept = []
        for attempt in plan.attempts:
            if index in keep:
                kept.append(attempt)
            index += 1
        plan.attempts = kept


def _tile_worker(args) -> PrepareStats:
    plan, raster_paths, out_dir, seed = args
    return prepare_tile(plan, {k: DiskRaster(p) for k, p in raster_paths.items()}, out_dir, seed)


def prepare_city(root: str | os.PathLike, out_dir: str | os.PathLike, city: str, split: str, *,
                 seed: int = 0, workers: int = 1, max_samples: int | None = None,
                 cache_dir: str | os.PathLike | None = None, console=None) -> PrepareStats:
    """Prepare the successor-LGP samples of one city/split into ``out_dir`` (flat, resumable).

    ``max_samples`` caps the sample attempts (so the samples) of the city/split; ``cache_dir``
    (default ``out_dir/.cache``) holds the decoded city images. ``split`` "eval" or "test" also
    writes ``out_dir/annotations.pickle`` under that split key (other cities already in it are
    kept). The test tiles are absent from the public release: ``"test"`` needs a copy that has
    ``<root>/<city>/tiles/test/``.
    """
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = console or Console()
    root, out_dir = Path(root), Path(out_dir)
    cache_dir = Path(cache_dir) if cache_dir is not None else out_dir / ".cache"
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {SPLITS}")
    files = city_files(root, city)
    tile_dir = root / city / "tiles" / split
    if not tile_dir.is_dir():
        hint = (" (the public UrbanLaneGraph release withholds the test tiles; they are needed for the "
                "test split)" if split == "test" else "")
        raise FileNotFoundError(f"{tile_dir}: no tile directory for split {split!r}{hint}")
    tiles = sorted(tile_dir.glob("*.gpickle"))
    if not tiles:
        raise ValueError(f"{tile_dir}: no *.gpickle tile graphs")
    remove_stale_temporaries(out_dir, cache_dir)

    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    with Progress(*columns, console=console) as progress:
        raster_paths = {}
        for role, png in files.items():
            task = progress.add_task(f"decode {png.name}", total=None)
            raster_paths[role] = cached_raster(
                png, cache_dir, lambda done, total, t=task: progress.update(t, completed=done, total=total))
            progress.update(task, visible=False)
        rasters = {role: DiskRaster(p) for role, p in raster_paths.items()}
        shapes = {role: r.shape[:2] for role, r in rasters.items()}
        if len(set(shapes.values())) != 1:
            raise ValueError(f"{root / city}: city images differ in size: "
                             + ", ".join(f"{files[r].name} {s[1]}x{s[0]}" for r, s in shapes.items()))

        task = progress.add_task("plan walks", total=len(tiles))
        plans = []
        for path in tiles:
            plans.append(plan_tile(path, seed))
            progress.advance(task)
        progress.update(task, visible=False)
        _cap_plans(plans, max_samples)

        stats = PrepareStats()
        for plan in plans:
            if plan.skip_reason is not None:
                stats.skipped_tiles[plan.skip_reason] += 1
                console.print(f"[yellow]skipped tile {plan.path}: {plan.skip_detail or plan.skip_reason}")
        todo = [p for p in plans if p.skip_reason is None]
        task = progress.add_task(f"{city}/{split} samples", total=sum(len(p.attempts) for p in todo))
        per_tile: dict[str, PrepareStats] = {}
        if workers <= 1:
            for plan in todo:
                per_tile[plan.tile_id] = prepare_tile(plan, rasters, out_dir, seed,
                                                      on_attempt=lambda: progress.advance(task))
        else:
            import multiprocessing

            jobs = [(plan, raster_paths, out_dir, seed) for plan in todo]
            with multiprocessing.get_context("spawn").Pool(workers) as pool:
                for plan, result in zip(todo, pool.imap(_tile_worker, jobs)):
                    per_tile[plan.tile_id] = result
                    progress.advance(task, len(plan.attempts))
        for plan in todo:
            stats.add(per_tile[plan.tile_id])
        stats.tiles = len(plans)

    if split in ANNOTATED_SPLITS:
        _write_city_annotations(out_dir, city, stats.sample_ids, split)
    return stats


def _write_city_annotations(out_dir: Path, city: str, sample_ids: list[str], split: str = "eval") -> Path:
    """Merge this city's sample graphs into ``out_dir/annotations.pickle`` (benchmark format, key ``split``)."""
    path = out_dir / "annotations.pickle"
    graphs: dict[str, dict[str, nx.DiGraph]] = {}
    if path.exists():
        existing = load_benchmark_pickle(path)
        other = sorted({s for c in existing.values() for s in c} - {split})
        if other:
            raise ValueError(f"{path}: holds split {other[0]!r}; prepare the {split} split into another directory")
        graphs = {c: dict(s.get(split, {})) for c, s in existing.items()}
    graphs[city] = {sid: load_graph_pickle(_graph_file(out_dir, sid)) for sid in sorted(sample_ids)}
    return write_annotations(out_dir, dict(sorted(graphs.items())), split)
