"""DataLoaders of the training run and of prediction: which dataset, sampler and collation.

* :func:`train_batches`: the endless, step-seeded training batches of a run config
  (:func:`algt.training.fit`);
* :func:`build_val_loader`: its validation loader;
* :func:`sample_dir_loader`: every complete sample of a directory in order, in the model's view,
  for prediction and scoring (:func:`algt.pipeline.predict_directory`, validation).
"""

from __future__ import annotations

import os
from typing import Iterator, Mapping

import torch
from torch.utils.data import DataLoader

from algt.data.dataset import SampleDirDataset, StepBatchSampler, SyntheticStream, collate_fn, sample_to_item
from algt.data.view import View
from algt.graph.representation import Representation

__all__ = ["train_batches", "build_val_loader", "sample_dir_loader"]


def sample_dir_loader(sample_dir: str | os.PathLike, view: View | None = None, batch_size: int = 8,
                      representation: Representation = Representation(), num_workers: int = 0,
                      cache: bool = False) -> DataLoader:
    """Batches ``(images (B, 3, s, s), targets)`` of the samples of ``sample_dir`` in
    :func:`algt.data.sample.list_samples` order, without the SDF masks; ``view``: the model's
    ``(input_crop, input_size)``; ``representation``: the GT paths' encoding in the targets."""
    dataset = SampleDirDataset(sample_dir, representation, with_masks=False, view=view, cache=cache)
    return DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate_fn, num_workers=num_workers)


class _ListDataset(torch.utils.data.Dataset):
    def __init__(self, items):
        self.items = items

    def __len__(self):
        return len(self.items)

    def __getitem__(self, i):
        return self.items[i]


def train_batches(cfg: Mapping, start_step: int, rank: int = 0, world: int = 1) -> Iterator:
    """Endless training batches ``(images, targets)`` of a run config from global step
    ``start_step`` on, for rank ``rank`` of ``world``: the synthetic stream (``data.stream``) or
    ``data.train_dir`` through :class:`StepBatchSampler` (the SDF masks are read only when a stage
    trains the regressor masks)."""
    data, m = cfg["data"], cfg["model"]
    rep = Representation.from_config(m)
    view = (m["input_crop"], m["input_size"])
    augment = data["augment"] if data["augment"]["enabled"] else None
    g = torch.Generator().manual_seed(int(cfg["seed"]))  # keeps DataLoader seeding off the global RNG
    workers = int(data["num_workers"])
    if data["stream"]:
        stream = SyntheticStream(int(cfg["seed"]), data["stream_split"], rep, augment, rank=rank, world_size=world,
                                 batch_size=int(data["batch_size"]), start_step=start_step, view=view,
                                 levers=data["levers"], lever_share=float(data["lever_share"]),
                                 negative_share=float(data["negative_share"]))
        return iter(stream)
    if not data["train_dir"]:
        raise ValueError("config: set data.train_dir (a sample directory) or data.stream=true")
    # the SDF target images are read only when a stage trains the regressor masks
    with_masks = any({**cfg["loss"], **s["losses"]}["mask_weight"] > 0 for s in cfg["stages"])
    dataset = SampleDirDataset(data["train_dir"], rep, augment, with_masks=with_masks, view=view,
                               cache=bool(data["cache"]))
    sampler = StepBatchSampler(len(dataset), int(data["batch_size"]), int(cfg["seed"]), start_step, rank, world)
    return iter(DataLoader(dataset, batch_sampler=sampler, collate_fn=collate_fn, num_workers=workers,
                           generator=g))


def build_val_loader(cfg: Mapping) -> DataLoader | None:
    """Validation loader from ``data.val_dir`` or ``data.val_samples`` synthetic val samples (or None)."""
    data, m = cfg["data"], cfg["model"]
    rep = Representation.from_config(m)
    view = (m["input_crop"], m["input_size"])
    if data["val_dir"]:
        return sample_dir_loader(data["val_dir"], view, int(data["batch_size"]), rep,
                                 num_workers=int(data["num_workers"]), cache=bool(data["cache"]))
    if data["val_samples"]:
        from algt.data.synthetic import generate_samples

        samples = generate_samples(int(data["val_samples"]), seed=int(cfg["seed"]), split="eval")
        dataset = _ListDataset([sample_to_item(s, rep, view=view, with_masks=False) for _, s in samples])
    else:
        return None
    return DataLoader(dataset, batch_size=int(data["batch_size"]), shuffle=False, collate_fn=collate_fn,
                      num_workers=int(data["num_workers"]))
