"""Training data: samples as (image, target) pairs, deterministic batch order, augmentation.

One item is ``(image, target)``:

* ``image``: float32 tensor (3, 512, 512) in [0, 1], the RGB context crop, or, with a ``view``
  ``(input_crop, input_size)``, the model's view of it (:func:`algt.data.view.model_view`:
  (3, s, s)), made before augmentation so that it is cheap at a small model input;
* ``target``: dict with ``points`` float32 (K, n_cp, 2), the K maximal GT paths in the model's
  representation, normalised to [0, 1] of the ROI (``x / 256``, ``y / 256``); ``sdf_context`` and
  ``sdf_ego_context`` float32 (512, 512) in [0, 1] (PNG / 255; in the same view as the image);
  ``graph`` (the GT DiGraph, ROI pixels) and ``sample_id``.

The batch order depends only on ``(seed, step, rank)`` (:class:`StepBatchSampler`, and the stream
stream :class:`SyntheticStream`), so a resumed run sees the same batches as an uninterrupted
one. Augmentation is photometric only (colour jitter, blur, noise): the ego geometry and the driving
direction stay valid. Flips are not offered: mirroring an aerial image swaps right- and left-hand
traffic, which the real data never shows.
"""

from __future__ import annotations

import math
import os
from typing import Iterator, Mapping

import numpy as np
import torch
from torch.utils.data import Dataset, IterableDataset, Sampler

from algt.data.augment import augment_context
from algt.data.sample import Sample, list_samples, read_sample
from algt.data.view import View, model_view
from algt.graph.curves import to_normalised
from algt.graph.paths import graph_paths_points
from algt.graph.representation import Representation

__all__ = ["sample_to_item", "SampleDirDataset", "SyntheticStream", "StepBatchSampler",
           "augment_image", "rotate_hue", "collate_fn", "city_of"]

_MIX = 0x9E3779B97F4A7C15  # odd 64-bit constant: mixes (seed, position) into one seed


def _mix(*values: int) -> int:
    out = 0
    for v in values:
        out = (out * _MIX + int(v) + 1) % (1 << 63)
    return out


def city_of(sample_id: str) -> str:
    """City of an UrbanLaneGraph-style sample id (``austin_40_...`` -> ``austin``)."""
    return sample_id.split("_", 1)[0]


# RGB <-> YIQ (NTSC): a hue shift is a rotation of the (I, Q) chroma plane about the luma axis Y
_RGB_TO_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]])
_YIQ_TO_RGB = np.linalg.inv(_RGB_TO_YIQ)


def rotate_hue(image: torch.Tensor, shift: float) -> torch.Tensor:
    """(3, H, W) RGB in [0, 1] with its hue turned by ``shift`` of the hue circle (-0.5 .. 0.5), in
    the direction of torchvision's ``adjust_hue`` (red towards green for shift > 0): one 3x3 colour
    matrix, the chroma plane of YIQ rotated about the luma axis, so luma and greys are kept. Not
    the HSV shift of ``adjust_hue`` (whose round trip through HSV was half of the augmentation's
    time on a CPU): the same jitter, in another colour space."""
    c, s = math.cos(2 * math.pi * shift), math.sin(2 * math.pi * shift)
    rotation = np.array([[1.0, 0.0, 0.0], [0.0, c, s], [0.0, -s, c]])
    matrix = torch.from_numpy((_YIQ_TO_RGB @ rotation @ _RGB_TO_YIQ).astype(np.float32))
    return torch.einsum("ij,jhw->ihw", matrix, image).clamp_(0.0, 1.0)


def augment_image(image: torch.Tensor, cfg: Mapping, rng: np.random.Generator) -> torch.Tensor:
    """Photometric augmentation of (3, H, W) float [0, 1]: colour jitter, blur, noise."""
    import torchvision.transforms.functional as TF

    def factor(spread: float) -> float:
        return float(rng.uniform(1.0 - spread, 1.0 + spread))

    image = TF.adjust_brightness(image, factor(cfg["brightness"]))
    image = TF.adjust_contrast(image, factor(cfg["contrast"]))
    image = TF.adjust_saturation(image, factor(cfg["saturation"]))
    if cfg["hue"] > 0:
        image = rotate_hue(image, float(rng.uniform(-cfg["hue"], cfg["hue"])))
    if rng.random() < cfg["blur_prob"] and cfg["blur_sigma"] > 0:
        sigma = float(rng.uniform(0.1, cfg["blur_sigma"]))
        image = TF.gaussian_blur(image, kernel_size=2 * int(np.ceil(3 * sigma)) + 1, sigma=sigma)
    if cfg["noise_std"] > 0:
        noise = rng.standard_normal(size=image.shape, dtype=np.float32)
        image = image + cfg["noise_std"] * torch.from_numpy(noise)
    return image.clamp_(0.0, 1.0)


def sample_to_item(sample: Sample, representation: Representation, augment: Mapping | None = None,
                   rng: np.random.Generator | None = None, view: View | None = None,
                   with_masks: bool = True) -> tuple[torch.Tensor, dict]:
    """A :class:`Sample` -> ``(image, target)`` (module docstring): GT paths encoded in
    ``representation``, in the model's ``view`` if given, then augmented if ``augment`` is on;
    without the SDF targets if not ``with_masks``."""
    rgb = np.asarray(sample.rgb_context)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.shape[0] != rgb.shape[1]:
        raise ValueError(f"sample {sample.sample_id}: expected an RGB context image (512, 512, 3), got {rgb.shape}")
    image = torch.from_numpy(np.ascontiguousarray(rgb)).permute(2, 0, 1).float().div_(255.0)
    crop, size = view if view is not None else (None, None)
    image = model_view(image, crop, size)
    if augment is not None and augment.get("enabled", True):
        image = augment_image(image, augment, rng if rng is not None else np.random.default_rng())
    paths = [to_normalised(representation.encode(p)) for p in graph_paths_points(sample.graph)]
    points = np.stack(paths) if paths else np.zeros((0, representation.num_control_points, 2))
    target = {
        "points": torch.from_numpy(points.astype(np.float32)),
        "graph": sample.graph,
        "sample_id": sample.sample_id,
    }
    for key in ("sdf_context", "sdf_ego_context") if with_masks else ():
        sdf = torch.from_numpy(np.asarray(getattr(sample, key), dtype=np.float32) / 255.0)
        target[key] = model_view(sdf, crop, size)
    return image, target


class SampleDirDataset(Dataset):
    """Samples of one directory (synthetic or prepared real, :func:`algt.data.sample.read_sample`).

    Indexed by ``i`` or by ``(i, augment_seed)`` (what :class:`StepBatchSampler` yields): the seed
    fixes the augmentation of that draw, whichever worker process loads it. ``view``: the model's
    ``(input_crop, input_size)`` (items come in its view). ``cache``: keep every item, before
    augmentation, in memory after its first read (4 * 3 * s * s bytes per image of side s, plus the
    SDFs when read: 2 * 4 * s * s), so later epochs decode no PNG.
    """

    def __init__(self, root: str | os.PathLike, representation: Representation = Representation(),
                 augment: Mapping | None = None, with_masks: bool = True, view: View | None = None,
                 cache: bool = False):
        self.root = os.fspath(root)
        self.ids = list_samples(root)
        if not self.ids:
            raise FileNotFoundError(f"{root}: no complete samples (*-graph.gpickle) in this directory")
        self.representation = representation
        self.augment = augment
        self.with_masks = with_masks
        self.view = view
        self._cache: dict[int, tuple[torch.Tensor, dict]] | None = {} if cache else None

    def __len__(self) -> int:
        return len(self.ids)

    def __getitem__(self, index) -> tuple[torch.Tensor, dict]:
        i, seed = index if isinstance(index, tuple) else (index, None)
        item = self._cache.get(i) if self._cache is not None else None
        if item is None:
            sample = read_sample(self.root, self.ids[i], with_masks=self.with_masks)
            item = sample_to_item(sample, self.representation, view=self.view, with_masks=self.with_masks)
            if self._cache is not None:
                self._cache[i] = item
        image, target = item
        if self.augment is not None and self.augment.get("enabled", True) and seed is not None:
            image = augment_image(image.clone(), self.augment, np.random.default_rng(seed))
            image = augment_context(image, self.view, self.augment, seed)
        return image, dict(target)


class StepBatchSampler(Sampler):
    """Endless batches of ``(index, augment_seed)``; batch ``s`` of rank ``r`` depends only on
    ``(seed, s, r)``. Global draw ``g = (s * world + r) * batch + j`` takes element ``g % n`` of the
    permutation of epoch ``g // n``, so the ranks split every epoch without overlap."""

    def __init__(self, n: int, batch_size: int, seed: int, start_step: int = 0, rank: int = 0,
                 world_size: int = 1):
        if n <= 0:
            raise ValueError("StepBatchSampler needs at least one sample")
        self.n, self.batch_size, self.seed = n, batch_size, seed
        self.start_step, self.rank, self.world_size = start_step, rank, world_size
        self._perm: tuple[int, torch.Tensor] | None = None

    def _permutation(self, epoch: int) -> torch.Tensor:
        if self._perm is None or self._perm[0] != epoch:
            g = torch.Generator().manual_seed(_mix(self.seed, epoch))
            self._perm = (epoch, torch.randperm(self.n, generator=g))
        return self._perm[1]

    def batch(self, step: int) -> list[tuple[int, int]]:
        out = []
        for j in range(self.batch_size):
            g = (step * self.world_size + self.rank) * self.batch_size + j
            out.append((int(self._permutation(g // self.n)[g % self.n]), _mix(self.seed, g, 1)))
        return out

    def __iter__(self) -> Iterator[list[tuple[int, int]]]:
        step = self.start_step
        while True:
            yield self.batch(step)
            step += 1


class SyntheticStream(IterableDataset):
    """Synthetic samples drawn in memory, endlessly (``data.stream: true``): collated training
    batches, deterministic in ``(seed, rank, step)``, with no disk.

    Rank ``r`` of ``W`` reads the sample sequence of worlds ``r, r + W, r + 2W, ...``
    (:func:`algt.data.synthetic.world_samples`, ``SAMPLES_PER_WORLD`` samples each), so ranks never
    share a sample; the batch of step ``s`` is that sequence's samples ``s * B ... (s + 1) * B - 1``.
    A resumed run starts at its step (re-drawing at most one world's earlier samples). It yields
    whole batches from one reader (:func:`algt.data.loaders.train_batches` iterates it in the
    training process; in a ``DataLoader(batch_size=None)``, ``num_workers`` 0 or 1): a world's
    samples are cut in sequence, and the batches must not depend on the number of workers, which
    a resumed run may change (``data.num_workers``).
    """

    def __init__(self, seed: int, split: str = "train", representation: Representation = Representation(),
                 augment: Mapping | None = None, rank: int = 0, world_size: int = 1, batch_size: int = 8,
                 start_step: int = 0, view: View | None = None, levers=(), lever_share: float = 1.0,
                 negative_share: float = 0.0):
        self.seed, self.split = seed, split
        self.levers, self.lever_share, self.negative_share = tuple(levers), lever_share, negative_share
        self.representation, self.augment = representation, augment
        self.rank, self.world_size = rank, world_size
        self.batch_size, self.start_step = batch_size, start_step
        self.view = view

    def samples(self, start: int) -> Iterator[tuple[int, Sample]]:
        """``(draw, sample)`` of this rank's sequence from draw ``start`` on."""
        import itertools

        from algt.data.synthetic import SAMPLES_PER_WORLD, world_samples

        per_world = SAMPLES_PER_WORLD[self.split]
        j, skip = divmod(start, per_world)
        draw = start - skip
        for w in itertools.count(self.rank + j * self.world_size, self.world_size):
            for _, sample in world_samples(self.seed, self.split, w, self.levers, self.lever_share,
                                           self.negative_share):
                if draw >= start:
                    yield draw, sample
                draw += 1

    def __iter__(self) -> Iterator[tuple[torch.Tensor, list[dict]]]:
        if torch.utils.data.get_worker_info() is not None and torch.utils.data.get_worker_info().num_workers > 1:
            raise ValueError("the synthetic stream needs data.num_workers=0 (its order must be deterministic)")
        batch = []
        for draw, sample in self.samples(self.start_step * self.batch_size):
            rng = np.random.default_rng(_mix(self.seed, self.rank, draw, 2))
            batch.append(sample_to_item(sample, self.representation, self.augment, rng, self.view))
            if len(batch) == self.batch_size:
                yield collate_fn(batch)
                batch = []


def collate_fn(batch: list[tuple[torch.Tensor, dict]]) -> tuple[torch.Tensor, list[dict]]:
    """Stack the images (B, 3, s, s); keep the targets as a list of dicts (K_i varies)."""
    images, targets = zip(*batch)
    return torch.stack(images), list(targets)
