"""``SyntheticStream``: synthetic samples drawn in memory, endlessly, for training without disk."""

from __future__ import annotations

import itertools
from typing import Iterator

import torch
import torch.distributed as dist

from algt.data.sample import Sample
from algt.data.synthetic.generator import _check_split, world_samples


def _stream_position() -> tuple[int, int]:
    """(index, count) of this reader among all DDP ranks x dataloader workers."""
    rank, world_size = 0, 1
    if dist.is_available() and dist.is_initialized():
        rank, world_size = dist.get_rank(), dist.get_world_size()
    info = torch.utils.data.get_worker_info()
    worker, workers = (info.id, info.num_workers) if info is not None else (0, 1)
    return rank * workers + worker, world_size * workers


class SyntheticStream(torch.utils.data.IterableDataset):
    """Endless in-memory stream of :class:`Sample` objects, driven by ``seed``.

    Reader ``r`` of ``R`` (``R`` = DDP ranks x dataloader workers) draws worlds ``r, r + R, ...``,
    so readers never repeat each other's samples and each reader's sequence is deterministic.
    One reader alone yields exactly ``generate_samples(∞, seed, split)``. ``set_epoch(e)`` moves to
    a fresh, equally deterministic sequence of worlds.
    """

    def __init__(self, seed: int, split: str = "train"):
        super().__init__()
        _check_split(split)
        self.seed = seed
        self.split = split
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __iter__(self) -> Iterator[Sample]:
        index, count = _stream_position()
        seed = self.seed if self.epoch == 0 else self.seed + 1_000_003 * self.epoch
        for w in itertools.count(index, count):
            for _, sample in world_samples(seed, self.split, w):
                yield sample
