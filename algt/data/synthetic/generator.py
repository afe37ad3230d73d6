"""Sampling successor-LGP samples from synthetic worlds: on disk or as an endless stream.

One world (2304 px square, about 350 m) is built and rendered per (seed, split, world index) and
``SAMPLES_PER_WORLD[split]`` samples are cut from it, as the real preparation cuts many samples
from one city tile. Sample ``i`` of a split always comes from world ``i // SAMPLES_PER_WORLD``,
so a split can be written by several processes and still be byte-identical.
"""

from __future__ import annotations

import contextlib
import copy
import itertools
import os
from pathlib import Path
from typing import Iterator

import numpy as np

from algt.data.extract import (SampleRejected, SplitQuota, array_reader, extract_offlane_sample, extract_sample,
                               noisy_pose, offlane_poses)
from algt.data.sample import Sample, sample_exists, write_annotations, write_sample
from algt.data.synthetic.render import (DEFAULT_LEVER_SHARE, DEFAULT_LEVERS, centerline_raster, check_lever_share,
                                        check_levers, render_world)
from algt.data.synthetic.styles import STYLE_PRESETS, STYLES
from algt.fileio import make_directory
from algt.data.synthetic.world import build_world

SPLITS = {"train": 0, "eval": 1}
SAMPLES_PER_WORLD = {"train": 256, "eval": 24}
MAX_WORLD_ATTEMPTS = 8


def _check_split(split: str) -> None:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}: expected one of {sorted(SPLITS)}")


def world_style(seed: int, world_index: int) -> str:
    """Style preset of a world: the presets take turns, so every split covers all of them."""
    return STYLES[(world_index + seed) % len(STYLES)]


def sample_id(seed: int, split: str, world_index: int, k: int) -> str:
    """Id of the ``k``-th sample of a world: ``<style>_<seed>_<split digit><world:05d>_<k:03d>``,
    e.g. ``austin_7_100012_003`` (eval split, world 12); the city (style) comes first."""
    return f"{world_style(seed, world_index)}_{seed}_{SPLITS[split]}{world_index:05d}_{k:03d}"


def uses_levers(k: int, lever_share: float) -> bool:
    """Whether the ``k``-th sample of a world is cut from its lever rendering: a share
    ``lever_share`` of the samples, spread evenly (at 0.5 every odd ``k``)."""
    return int((k + 1) * lever_share) > int(k * lever_share)


def resolve_levers(levers=None, lever_share: float | None = None) -> tuple[tuple[str, ...], float]:
    """``(levers, lever_share)`` with the defaults for None, checked; a rendering that draws no
    lever (none named, or a share of 0) is ``((), 1.0)``, so every plain rendering reads alike."""
    levers = check_levers(DEFAULT_LEVERS if levers is None else levers)
    lever_share = check_lever_share(DEFAULT_LEVER_SHARE if lever_share is None else lever_share)
    return ((), 1.0) if not levers or lever_share == 0 else (levers, lever_share)


def check_negative_share(share, split: str = "train") -> float:
    """``share`` as a float in [0, 1) (the share of off-lane samples); ValueError otherwise, and
    for a share above 0 on a split other than train (the benchmark's samples all start on a lane)."""
    try:
        share = float(share)
    except (TypeError, ValueError):
        raise ValueError(f"negative share must be a number in [0, 1), got {share!r}") from None
    if not 0.0 <= share < 1.0:
        raise ValueError(f"negative share must be in [0, 1), got {share}")
    if share > 0 and split != "train":
        raise ValueError(f"off-lane (negative) samples are for the train split, not {split!r}")
    return share


def world_samples(seed: int, split: str, world_index: int, levers=None,
                  lever_share: float | None = None, negative_share: float = 0.0) -> Iterator[tuple[str, Sample]]:
    """The ``SAMPLES_PER_WORLD[split]`` samples of one world as (style name, Sample); ``levers``:
    the renderer's realism levers (:data:`algt.data.synthetic.render.LEVERS`; None: the default
    ones). The levers draw from their own generator: they change pixels only, never the samples' poses.
    ``lever_share`` (None: the default): the share of the samples cut from the world rendered with
    the levers (:func:`uses_levers`); the others are cut from the same world rendered without them,
    so both renderings of one world are seen in training. ``negative_share``: the chance that a
    sample is cut at a pose off every lane (:func:`algt.data.extract.offlane_poses`), with no
    successor graph; drawn from a generator of its own, so the other samples' poses are unchanged."""
    _check_split(split)
    levers, lever_share = resolve_levers(levers, lever_share)
    negative_share = check_negative_share(negative_share, split)
    both = lever_share < 1.0  # levers on some samples only: the world is rendered both ways
    style_name = world_style(seed, world_index)
    style = STYLE_PRESETS[style_name]
    wanted = SAMPLES_PER_WORLD[split]
    made = 0
    for attempt in range(MAX_WORLD_ATTEMPTS):  # a world too sparse for `wanted` samples: another one
        rng = np.random.default_rng(np.random.SeedSequence([seed, SPLITS[split], world_index, attempt]))
        world = build_world(rng)
        lever_rng = np.random.default_rng(np.random.SeedSequence([seed, SPLITS[split], world_index, attempt, 1]))
        # the plain rendering from a copy of the generator: the levers leave its draws as they are,
        # so both renderings end with it in the same state and the poses below are the same
        plain_rgb = render_world(world, style, copy.deepcopy(rng))[0] if both else None
        rgb, drivable = render_world(world, style, rng, levers, lever_rng)
        centerlines = centerline_raster(world)
        readers = dict(drivable_reader=array_reader(drivable), centerline_reader=array_reader(centerlines))
        rgb_readers = (array_reader(rgb if plain_rgb is None else plain_rgb), array_reader(rgb))  # (plain, levers)
        negative_rng = np.random.default_rng(np.random.SeedSequence([seed, SPLITS[split], world_index, attempt, 2]))
        negative_poses = offlane_poses(centerlines, negative_rng) if negative_share else iter(())
        quota = SplitQuota()

        def negative_next() -> bool:  # one draw per sample index
            return bool(negative_share) and negative_rng.random() < negative_share

        negative = negative_next()
        for node in rng.permutation(np.asarray(world.ego_candidates)):
            while negative and (pose := next(negative_poses, None)) is not None:
                sid = sample_id(seed, split, world_index, made)
                yield style_name, extract_offlane_sample(sid, pose, rgb_readers[uses_levers(made, lever_share)],
                                                         **readers)
                made += 1
                if made == wanted:
                    return
                negative = negative_next()
            pose = noisy_pose(world.lane_graph, int(node), rng)
            sid = sample_id(seed, split, world_index, made)
            rgb_reader = rgb_readers[uses_levers(made, lever_share)]
            try:
                sample = extract_sample(sid, world.lane_graph, int(node), pose, accept=quota.accept,
                                        rgb_reader=rgb_reader, **readers)
            except SampleRejected:
                continue
            yield style_name, sample
            made += 1
            if made == wanted:
                return
            negative = negative_next()
    raise RuntimeError(f"world {world_index} (seed {seed}, {split}) gave only {made} of {wanted} samples")


def generate_samples(num_samples: int, seed: int, split: str = "train", levers=None,
                     lever_share: float | None = None, negative_share: float = 0.0) -> Iterator[tuple[str, Sample]]:
    """The first ``num_samples`` samples of a split as (city = style name, Sample); deterministic."""
    _check_split(split)
    stream = (item for w in itertools.count()
              for item in world_samples(seed, split, w, levers, lever_share, negative_share))
    return itertools.islice(stream, num_samples)


def _world_jobs(num_samples: int, split: str) -> list[tuple[int, int]]:
    per = SAMPLES_PER_WORLD[split]
    return [(w, min(per, num_samples - w * per)) for w in range(-(-num_samples // per))]


def _write_world(job: tuple) -> tuple[int, int]:
    """Write the first ``count`` samples of one world (skipping a world already complete)."""
    out_dir, seed, split, world_index, count, levers, lever_share, negative_share = job
    if all(sample_exists(out_dir, sample_id(seed, split, world_index, k)) for k in range(count)):
        return world_index, count
    samples = world_samples(seed, split, world_index, levers, lever_share, negative_share)
    for _, sample in itertools.islice(samples, count):
        if not sample_exists(out_dir, sample.sample_id):
            write_sample(out_dir, sample)
    return world_index, count


@contextlib.contextmanager
def _single_threaded_cv2():
    """OpenCV at one thread while worker processes are forked (and restored after).

    Each worker then inherits a one-thread OpenCV. Changing the thread count inside a forked
    child instead hangs it as soon as the parent had used OpenCV's thread pool before the fork.
    """
    import cv2

    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)


RENDERING_FILE = "synth.json"  # how a split directory's samples were rendered
# what a directory written before a key of the file existed holds: no levers, no off-lane samples
_RENDERING_BEFORE_THE_FILE = {"levers": [], "lever_share": 1.0, "negative_share": 0.0}


def _check_rendering(out_dir: Path, rendering: dict) -> None:
    """Refuse to add samples to a directory whose samples were rendered otherwise (its
    :data:`RENDERING_FILE`; a directory without one holds plain samples, as before the levers
    could be chosen), since complete samples there are kept, not rewritten; then record ``rendering``."""
    import json

    from algt.fileio import atomic_write

    path = out_dir / RENDERING_FILE
    if path.exists():
        try:
            before = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{path}: unreadable ({err}); remove it or write to another directory") from None
    else:
        before = {} if any(out_dir.glob("*-graph.gpickle")) else None
    if before is not None:
        before = {**_RENDERING_BEFORE_THE_FILE, **before}
    if before is not None and any(before.get(key, value) != value for key, value in rendering.items()):
        raise ValueError(f"{out_dir}: holds samples rendered with {before}, not {rendering} ({RENDERING_FILE}); "
                         f"complete samples are kept, so write these to another directory")
    if not path.exists():
        atomic_write(path, json.dumps(rendering, indent=1))


def write_split(out_dir: str | os.PathLike, num_samples: int, seed: int, split: str = "train",
                workers: int = 1, progress: bool = True, levers=None, lever_share: float | None = None,
                negative_share: float = 0.0) -> Path:
    """Write ``num_samples`` samples (and, for ``split="eval"``, ``annotations.pickle``); ``levers``,
    ``lever_share`` and ``negative_share``: see :func:`world_samples`."""
    _check_split(split)
    levers, lever_share = resolve_levers(levers, lever_share)
    negative_share = check_negative_share(negative_share, split)
    if num_samples < 1:
        raise ValueError(f"num_samples must be >= 1, got {num_samples}")
    out_dir = Path(out_dir)
    make_directory(out_dir)
    _check_rendering(out_dir, {"seed": seed, "split": split, "levers": list(levers), "lever_share": lever_share,
                               "negative_share": negative_share})
    jobs = [(out_dir, seed, split, w, n, levers, lever_share, negative_share)
            for w, n in _world_jobs(num_samples, split)]
    from rich.progress import Progress

    with Progress(disable=not progress) as bar:
        task = bar.add_task(f"synth {split} -> {out_dir}", total=num_samples)
        if workers <= 1:
            for job in jobs:
                bar.advance(task, _write_world(job)[1])
        else:
            import multiprocessing

            with _single_threaded_cv2(), multiprocessing.get_context("fork").Pool(workers) as pool:
                for _, count in pool.imap_unordered(_write_world, jobs):
                    bar.advance(task, count)
    if split == "eval":
        from algt.graph.io import load_graph_pickle

        graphs: dict[str, dict] = {}
        for _, _, _, w, n, *_ in jobs:
            for k in range(n):
                sid = sample_id(seed, split, w, k)
                graphs.setdefault(world_style(seed, w), {})[sid] = load_graph_pickle(out_dir / f"{sid}-graph.gpickle")
        write_annotations(out_dir, graphs, split="eval")
    return out_dir
