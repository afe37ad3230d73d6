"""Context dropout: a training view padded like the real ROI-only input."""

import torch

from algt.data.augment import augment_context, drop_context, roi_box
from algt.data.view import model_view


def test_roi_box_in_each_view():
    assert roi_box(128, 256) == (0, 128)  # the demo's view is the ROI: nothing to drop
    assert roi_box(128, 512) == (32, 96)  # the whole context at 128 px: the ROI is its centre half
    assert roi_box(512, None) == (128, 384)


def test_dropped_context_is_the_padded_roi():
    context = torch.rand(3, 512, 512)
    padded = torch.zeros_like(context)
    padded[:, 128:384, 128:384] = context[:, 128:384, 128:384]  # what algt predict --image feeds
    got = drop_context(model_view(context, 512, 128), 512)
    want = model_view(padded, 512, 128)
    inside = slice(33, 95)  # away from the border the antialiased resize blends
    assert torch.allclose(got[:, inside, inside], want[:, inside, inside])
    assert got[:, :32].abs().max() == 0 and got[:, :, 96:].abs().max() == 0


def test_probability_and_determinism():
    image = torch.rand(3, 128, 128)
    cfg = {"context_dropout": 0.5}
    dropped = [not torch.equal(augment_context(image, (512, 128), cfg, s), image) for s in range(200)]
    assert 70 < sum(dropped) < 130
    assert all(torch.equal(augment_context(image, (512, 128), cfg, 7), augment_context(image, (512, 128), cfg, 7))
               for _ in range(3))
    assert torch.equal(augment_context(image, (512, 128), {}, 1), image)
    assert torch.equal(augment_context(image, (256, 128), {"context_dropout": 1.0}, 1), image)
