import numpy as np
import pytest
import torch

from algt.data.dataset import SampleDirDataset, StepBatchSampler, augment_image, collate_fn, rotate_hue, sample_to_item
from algt.data.sample import FILE_KINDS
from algt.graph.curves import to_pixels
from algt.graph.paths import graph_paths_points
from algt.graph.representation import Representation
from helpers_engine import make_sample, write_samples


def test_item_shapes_and_targets(tmp_path):
    ids = write_samples(tmp_path, 2)
    ds = SampleDirDataset(tmp_path, Representation("polyline", 20))
    image, target = ds[0]
    assert image.shape == (3, 512, 512) and image.dtype == torch.float32
    rgb = make_sample(ids[0], 0).rgb_context  # the picture written, RGB uint8 (H, W, 3)
    torch.testing.assert_close(image, torch.from_numpy(rgb).permute(2, 0, 1).double().div(255).float())
    paths = graph_paths_points(target["graph"])
    assert target["points"].shape == (len(paths), 20, 2)
    # endpoints of each encoded path are the GT path's endpoints, in normalised ROI coordinates
    for p, enc in zip(paths, target["points"].numpy()):
        np.testing.assert_allclose(to_pixels(enc[[0, -1]]), p[[0, -1]], atol=1e-3)
    assert target["sdf_context"].shape == (512, 512) and float(target["sdf_context"].max()) == 1.0
    assert target["sample_id"] == ds.ids[0]
    images, targets = collate_fn([ds[0], ds[1]])
    assert images.shape == (2, 3, 512, 512) and len(targets) == 2


def test_bezier_targets():
    _, target = sample_to_item(make_sample("a_0", 1), Representation("bezier", 10))
    assert target["points"].shape[1:] == (11, 2)


def test_augmentation_is_photometric_and_seeded():
    sample = make_sample("a_0", 1)
    cfg = {"brightness": 0.3, "contrast": 0.3, "saturation": 0.3, "hue": 0.05, "blur_prob": 1.0,
           "blur_sigma": 1.5, "noise_std": 0.05, "enabled": True}
    plain, t0 = sample_to_item(sample, Representation("polyline", 20))
    a, t1 = sample_to_item(sample, Representation("polyline", 20), cfg, np.random.default_rng(3))
    b, _ = sample_to_item(sample, Representation("polyline", 20), cfg, np.random.default_rng(3))
    assert torch.equal(a, b) and not torch.equal(a, plain)
    assert torch.equal(t0["points"], t1["points"])  # the geometry is untouched
    assert 0.0 <= a.min() and a.max() <= 1.0
    # brightness alone scales every pixel by one factor in [1 - 0.3, 1 + 0.3], clipped at 1
    only = {**cfg, "contrast": 0.0, "saturation": 0.0, "hue": 0.0, "blur_prob": 0.0, "noise_std": 0.0}
    f = np.random.default_rng(5).uniform(0.7, 1.3)
    bright = augment_image(plain.clone(), only, np.random.default_rng(5))
    torch.testing.assert_close(bright, (plain * f).clamp(0.0, 1.0))
    assert augment_image(plain.clone(), cfg, np.random.default_rng(4)).shape == plain.shape


def test_step_sampler_depends_on_step_only_and_splits_ranks():
    s = StepBatchSampler(10, 3, seed=5)
    it = iter(s)
    first = [next(it) for _ in range(7)]
    resumed = iter(StepBatchSampler(10, 3, seed=5, start_step=4))
    assert [next(resumed) for _ in range(3)] == first[4:]
    # ranks of one step draw different elements; one epoch over both ranks covers every sample
    r0 = StepBatchSampler(10, 5, seed=5, rank=0, world_size=2).batch(0)
    r1 = StepBatchSampler(10, 5, seed=5, rank=1, world_size=2).batch(0)
    assert sorted(i for i, _ in r0 + r1) == list(range(10))


def test_missing_and_bad_files_are_named(tmp_path):
    ids = write_samples(tmp_path, 1)
    ds = SampleDirDataset(tmp_path)
    (tmp_path / f"{ids[0]}-{FILE_KINDS['sdf_ego_context']}").unlink()
    with pytest.raises(FileNotFoundError, match="sdf-ego-context.png: missing"):
        ds[0]
    with pytest.raises(FileNotFoundError, match="no complete samples"):
        (tmp_path / "empty").mkdir()
        SampleDirDataset(tmp_path / "empty")


def test_view_is_the_models_crop_and_resize(tmp_path):
    from algt.data.view import model_view

    sample = make_sample("a_0", 1)
    full, t_full = sample_to_item(sample, Representation("polyline", 20))
    roi, t_roi = sample_to_item(sample, Representation("polyline", 20), view=(256, None))
    assert roi.shape == (3, 256, 256) and torch.equal(roi, full[:, 128:384, 128:384])  # the ROI itself
    assert torch.equal(t_roi["points"], t_full["points"])  # ROI-normalised: independent of the view
    small, t_small = sample_to_item(sample, Representation("polyline", 20), view=(320, 80))
    assert small.shape == (3, 80, 80) and t_small["sdf_context"].shape == (80, 80)
    torch.testing.assert_close(small, model_view(full[None], 320, 80)[0])
    _, no_sdf = sample_to_item(sample, Representation("polyline", 20), with_masks=False)
    assert "sdf_context" not in no_sdf and "sdf_ego_context" not in no_sdf


def test_cache_reads_each_sample_once_and_keeps_it_unaugmented(tmp_path):
    ids = write_samples(tmp_path, 2)
    aug = {"brightness": 0.3, "contrast": 0.3, "saturation": 0.3, "hue": 0.0, "blur_prob": 0.0,
           "blur_sigma": 0.0, "noise_std": 0.05, "enabled": True}
    cached = SampleDirDataset(tmp_path, augment=aug, with_masks=False, view=(None, 64), cache=True)
    plain = SampleDirDataset(tmp_path, augment=aug, with_masks=False, view=(None, 64))
    first = cached[(0, 7)][0]
    for path in tmp_path.glob(f"{ids[0]}-*"):
        path.unlink()  # a second read of sample 0 would now fail: the cache must serve it
    again, target = cached[(0, 7)]
    assert torch.equal(first, again)
    torch.testing.assert_close(plain[(1, 7)][0], cached[(1, 7)][0])  # a cached item = a fresh one
    other = cached[(0, 8)][0]
    assert not torch.equal(first, other)  # another draw, another augmentation of the same cached image
    assert torch.equal(cached[0][0], cached[0][0]) and cached[0][0].shape == (3, 64, 64)
    assert "sdf_context" not in target
    with pytest.raises(FileNotFoundError):
        plain[0]


def test_synthetic_stream_batches_depend_only_on_seed_rank_and_step():
    import itertools

    from algt.data.dataset import SyntheticStream
    from algt.data.synthetic.generator import sample_id

    def batches(start_step=0, count=3):
        stream = SyntheticStream(5, "eval", Representation("polyline", 20), rank=1, world_size=2, batch_size=2,
                                 start_step=start_step, view=(None, 32))
        return list(itertools.islice(iter(stream), count))

    first = batches()
    ids = [[t["sample_id"] for t in targets] for _, targets in first]
    # rank 1 of 2 reads worlds 1, 3, ...: its first samples are world 1's, in order
    assert ids == [[sample_id(5, "eval", 1, k) for k in (2 * i, 2 * i + 1)] for i in range(3)]
    images, targets = first[0]
    assert images.shape == (2, 3, 32, 32) and targets[0]["points"].shape[1:] == (20, 2)
    resumed = batches(start_step=2, count=1)[0]  # a resumed run gets the batch of its step
    assert [t["sample_id"] for t in resumed[1]] == ids[2] and torch.equal(resumed[0], first[2][0])
    loader = torch.utils.data.DataLoader(SyntheticStream(5, "eval", batch_size=2), batch_size=None, num_workers=2)
    with pytest.raises(ValueError, match="num_workers"):
        next(iter(loader))


def test_synthetic_stream_renders_the_configs_levers():
    from algt.data.dataset import SyntheticStream

    def images(**levers):
        stream = SyntheticStream(5, "eval", Representation("polyline", 20), batch_size=2, view=(None, 32), **levers)
        return next(iter(stream))[0]

    plain, mixed = images(), images(levers=("camera",), lever_share=0.5)
    assert torch.equal(mixed[0], plain[0]) and not torch.equal(mixed[1], plain[1])  # sample 1 from the lever rendering


def test_synthetic_stream_cuts_the_configs_share_of_offlane_samples():
    from algt.data.dataset import SyntheticStream

    stream = SyntheticStream(5, "train", Representation("polyline", 20), batch_size=8, view=(None, 32),
                             negative_share=0.5)
    targets = next(iter(stream))[1]
    empty = [len(t["points"]) == 0 for t in targets]
    assert any(empty) and not all(empty)


def test_rotate_hue_turns_the_chroma_and_keeps_luma_and_greys():
    import torchvision.transforms.functional as TF

    torch.manual_seed(0)
    image = 0.3 + 0.4 * torch.rand(3, 8, 8)  # mid colours: nothing clipped by a small turn
    luma = torch.tensor([0.299, 0.587, 0.114])
    for shift in (0.02, -0.05):
        turned = rotate_hue(image, shift)
        assert torch.allclose(torch.einsum("c,chw->hw", luma, turned), torch.einsum("c,chw->hw", luma, image), atol=1e-5)
        assert (turned - image).abs().mean() > 0.005
    assert torch.allclose(rotate_hue(image, 0.0), image, atol=1e-6)
    assert torch.allclose(rotate_hue(image, 0.5), rotate_hue(image, -0.5), atol=1e-5)  # the same half turn
    grey = torch.full((3, 4, 4), 0.4)
    assert torch.allclose(rotate_hue(grey, 0.1), grey, atol=1e-6)
    red = torch.tensor([0.7, 0.3, 0.3]).view(3, 1, 1).expand(3, 2, 2).clone()
    for shift in (0.03, -0.03):  # the direction of torchvision's adjust_hue: red -> yellow (green up) for shift > 0
        ours, theirs = rotate_hue(red, shift), TF.adjust_hue(red, shift)
        assert torch.sign(ours[1] - ours[2]).equal(torch.sign(theirs[1] - theirs[2]))
        assert (torch.sign(ours[1] - ours[2]) == (1 if shift > 0 else -1)).all()
