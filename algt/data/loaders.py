"""DataLoaders of the training run and of prediction: which dataset, sampler and collation.

* :func:`sample_dir_loader`: every complete sample of a directory in order, in the model's view,
  for prediction and scoring (:func:`algt.pipeline.predict_directory`, validation).
"""

from __future__ import annotations

import os

from torch.utils.data import DataLoader

from algt.data.dataset import SampleDirDataset, View, collate_fn

__all__ = ["sample_dir_loader"]


def sample_dir_loader(sample_dir: str | os.PathLike, view: View | None = None, batch_size: int = 8,
                      representation: str = "polyline", n: int | None = 20, num_workers: int = 0,
                      cache: bool = False) -> DataLoader:
    """Batches ``(images (B, 3, s, s), targets)`` of the samples of ``sample_dir`` in
    :func:`algt.data.sample.list_samples` order, without the SDF masks; ``view``: the model's
    ``(input_crop, input_size)``; ``representation`` / ``n``: the GT paths' encoding in the targets."""
    dataset = SampleDirDataset(sample_dir, representation, n, with_targets=False, view=view, cache=cache)
    return DataLoader(dataset, batch_size=batch_size, shuffle=False, collate_fn=collate_fn, num_workers=num_workers)
