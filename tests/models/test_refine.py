import pytest
import torch

from algt.models import build_criterion, build_model
from algt.models.backbone import create_backbone
from algt.models.refine import PointRefiner

LITE = {"backbone": "efficientnet_lite0", "output_stride": 16, "frozen_stages": 3, "input_crop": 256,
        "input_size": 64, "hidden_dim": 32, "enc_layers": 1, "dec_layers": 2, "num_queries": 4, "nheads": 4,
        "dim_feedforward": 64, "dropout": 0.0, "points": 5, "refine_points": True, "aux_loss": True}


def test_lite0_returns_its_stride_4_and_8_maps_as_fine_features():
    net = create_backbone("efficientnet_lite0", output_stride=16).eval()
    x = torch.rand(2, 3, 64, 64)
    out = net(x, return_fine=True)
    assert [tuple(f.shape) for f in out["fine_features"]] == [(2, 24, 16, 16), (2, 40, 8, 8)]
    assert net.fine_channels == (24, 40)
    assert torch.equal(out["features"], net(x)["features"])  # the same features either way
    resnet = create_backbone("resnet18").eval()  # layer1 and layer2
    assert [tuple(f.shape) for f in resnet(x, return_fine=True)["fine_features"]] == [(2, 64, 16, 16), (2, 128, 8, 8)]
    assert resnet.fine_channels == (64, 128)
    assert create_backbone("pspnet-r18").fine_channels == ()


def test_refiner_starts_as_the_identity_and_its_shift_is_bounded():
    torch.manual_seed(0)
    refiner = PointRefiner((24, 40), dim=32, num_points=5, max_shift=0.05)
    fine = [torch.rand(2, 24, 16, 16), torch.rand(2, 40, 8, 8)]
    grid = torch.rand(2, 4, 5, 2) * 2 - 1
    assert torch.equal(refiner(fine, torch.rand(2, 4, 32), grid), grid)
    with torch.no_grad():  # the largest offsets the head can give stay within max_shift of the view
        for p in refiner.offset_head.parameters():
            p.normal_(0, 10)
    moved = refiner(fine, torch.rand(2, 4, 32), grid) - grid
    assert moved.abs().max() <= 2 * 0.05 + 1e-6 and moved.abs().max() > 0.05


def test_refiner_reads_the_fine_map_only_around_each_point():
    torch.manual_seed(0)
    refiner = PointRefiner((8,), dim=16, num_points=1, window=3)
    for p in refiner.offset_head.parameters():
        torch.nn.init.normal_(p)
    fine = torch.rand(1, 8, 16, 16)
    grid = torch.tensor([[[[-0.5, -0.5]]]])  # x, y = 3.5 px of the 16x16 map: the window touches cells 2..5
    queries = torch.rand(1, 1, 16)
    base = refiner([fine], queries, grid)
    far = fine.clone()
    far[..., 10:, 10:] += 5  # beyond the window
    assert torch.equal(refiner([far], queries, grid), base)
    near = fine.clone()
    near[..., 4, 5] += 5
    assert not torch.allclose(refiner([near], queries, grid), base)


def test_refine_points_model_keeps_the_unrefined_points_as_one_more_aux_output():
    torch.manual_seed(0)
    model = build_model(LITE).train()
    out = model(torch.rand(2, 3, 64, 64))
    assert len(out["aux_outputs"]) == 1 + 1  # dec_layers - 1 earlier layers, plus the unrefined last layer
    assert torch.allclose(out["aux_outputs"][-1]["pred_points"], out["pred_points"], atol=1e-6)  # identity at init
    targets = [{"points": torch.rand(1, 5, 2)}, {"points": torch.rand(2, 5, 2)}]
    with torch.no_grad():
        for p in model.refiner.offset_head.parameters():
            p.normal_(0, 0.1)
    out = model(torch.rand(2, 3, 64, 64))
    assert not torch.allclose(out["aux_outputs"][-1]["pred_points"], out["pred_points"])
    assert out["pred_points"].min() >= 0 and out["pred_points"].max() <= 1
    losses = build_criterion({"mask_weight": 0.0})(out, targets)
    losses["loss_points"].backward()
    assert model.refiner.project[0].weight.grad.abs().sum() > 0
    grad = model.points_head[0].weight.grad  # the refinement's input points are detached
    assert grad is None or not grad.any()
    eval_out = model.eval()(torch.rand(1, 3, 64, 64))
    assert eval_out["pred_points"].shape == (1, 4, 5, 2) and "aux_outputs" not in eval_out


def test_roi_and_grid_coordinates_round_trip():
    model = build_model(LITE)
    points = torch.rand(3, 5, 2)
    assert torch.allclose(model._grid_to_roi(model._roi_to_grid(points)), points, atol=1e-6)
    # with input_crop 256 the view is the ROI: its corners are grid_sample's -1 and 1
    assert torch.allclose(model._roi_to_grid(torch.tensor([0.0, 1.0])), torch.tensor([-1.0, 1.0]))


def test_refine_points_refuses_what_it_cannot_refine():
    with pytest.raises(ValueError, match="polyline"):
        build_model({**LITE, "representation": "bezier", "points": 3})
    with pytest.raises(ValueError, match="fine feature maps"):
        build_model({**LITE, "backbone": "pspnet-r18", "frozen_stages": None})
