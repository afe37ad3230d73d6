import pytest
import torch

from algt.models.backbone import create_backbone, list_backbones


SIZE = 32  # tiny input: stride-32 backbones give 1x1 maps, so batch 2 (BatchNorm needs > 1 value)

EXPECTED_STRIDE = {"pspnet": 8, "pspnet-r18": 8, "resnet18": 32, "resnet50": 32, "vit_b_16": 16,
                   "efficientnet_lite0": 32, "pspnet+resnet50": 8, "pspnet-r18+resnet18": 8,
                   "pspnet-r18+efficientnet_lite0": 8}


def test_registry_lists_the_method_backbones():
    assert set(EXPECTED_STRIDE) == set(list_backbones())


@pytest.mark.parametrize("name", sorted(EXPECTED_STRIDE))
def test_backbone_forward_backward(name):
    torch.manual_seed(0)
    kwargs = {"image_size": SIZE} if name == "vit_b_16" else {}
    if name in ("pspnet", "pspnet+resnet50"):
        kwargs["encoder"] = "resnet18"  # the dilated ResNet-50 backward takes seconds; its forward is tested below
    backbone = create_backbone(name, **kwargs)
    x = torch.randn(2, 3, SIZE, SIZE)
    out = backbone(x)
    side = SIZE // EXPECTED_STRIDE[name]
    assert out["features"].shape == (2, backbone.num_channels, side, side)
    has_regressor = name.startswith("pspnet")
    assert (backbone.regressor is not None) == has_regressor
    if has_regressor:
        assert out["context_mask"].shape == out["ego_mask"].shape == (2, 1, SIZE, SIZE)
    loss = sum(v.float().square().mean() for v in out.values())
    loss.backward()
    stem = next(p for p in backbone.parameters() if p.dim() == 4)
    assert stem.grad is not None and torch.isfinite(stem.grad).all()


@torch.no_grad()
def test_pspnet_default_encoder_is_a_dilated_resnet50():
    backbone = create_backbone("pspnet").eval()
    out = backbone(torch.randn(1, 3, SIZE, SIZE))
    assert out["features"].shape == (1, 512, SIZE // 8, SIZE // 8)
    assert backbone.regressor.ego_net.encoder.conv1.in_channels == 4


def test_pspnet_encoder_depth_and_output_stride_are_options():
    backbone = create_backbone("pspnet", encoder="resnet34", output_stride=16).eval()
    with torch.no_grad():
        out = backbone(torch.randn(1, 3, SIZE, SIZE))
    assert out["features"].shape[-1] == SIZE // 16
    assert out["ego_mask"].shape[-2:] == (SIZE, SIZE)


def test_bad_names_and_options_are_clear_errors():
    with pytest.raises(ValueError, match="unknown backbone 'resnet9'"):
        create_backbone("resnet9")
    with pytest.raises(ValueError, match="encoder"):
        create_backbone("resnet18", encoder="resnet50")
    with pytest.raises(ValueError, match="unknown encoder"):
        create_backbone("pspnet", encoder="resnet19")


@torch.no_grad()
def test_efficientnet_lite0_output_stride_keeps_the_pretrained_weights():
    coarse = create_backbone("efficientnet_lite0", pretrained=True).eval()
    fine = create_backbone("efficientnet_lite0", pretrained=True, output_stride=16).eval()
    coarse_state, fine_state = coarse.state_dict(), fine.state_dict()
    assert list(coarse_state) == list(fine_state)  # the same tensors by name, none missing or extra
    assert all(torch.equal(coarse_state[k], fine_state[k]) for k in coarse_state)
    x = torch.randn(1, 3, 64, 64)
    assert coarse(x)["features"].shape[-1] == 2 and fine(x)["features"].shape[-1] == 4
    assert create_backbone("efficientnet_lite0", output_stride=8)(x)["features"].shape[-1] == 8
    with pytest.raises(ValueError, match="output_stride must be 8, 16 or 32"):
        create_backbone("efficientnet_lite0", output_stride=4)


def test_efficientnet_lite0_frozen_stages_get_no_gradient_and_keep_their_statistics():
    torch.manual_seed(0)
    net = create_backbone("efficientnet_lite0", frozen_stages=3).train()
    body = net.body
    frozen, trained = body._blocks[4], body._blocks[5]  # stages 0-2 hold blocks 0-4
    before = frozen._bn1.running_mean.clone()
    net(torch.rand(2, 3, 64, 64))["features"].mean().backward()
    assert body._conv_stem.weight.grad is None and frozen._depthwise_conv.weight.grad is None
    assert trained._depthwise_conv.weight.grad is not None and body._conv_head.weight.grad is not None
    assert torch.equal(frozen._bn1.running_mean, before)  # eval-mode BatchNorm even under train()
    assert trained._bn1.training and not frozen._bn1.training
    with pytest.raises(ValueError, match="frozen_stages"):
        create_backbone("efficientnet_lite0", frozen_stages=9)
    with pytest.raises(ValueError, match="does not take"):
        create_backbone("resnet18", frozen_stages=1)


@pytest.mark.parametrize("output_stride", [32, 16])
def test_efficientnet_lite0_fused_for_inference_gives_the_same_outputs_without_batchnorm(output_stride):
    """BatchNorms folded into the convs and the stride-1 convs padded by the conv itself: the same
    features (fine maps too) up to float rounding, at an odd input size (asymmetric SAME padding)."""
    from algt.models import inference_copy

    torch.manual_seed(0)
    net = create_backbone("efficientnet_lite0", output_stride=output_stride)
    for bn in (m for m in net.modules() if isinstance(m, torch.nn.BatchNorm2d)):  # statistics away from 0 / 1
        bn.running_mean.uniform_(-0.5, 0.5)
        bn.running_var.uniform_(0.5, 2.0)
        bn.weight.data.uniform_(0.5, 1.5)
        bn.bias.data.uniform_(-0.2, 0.2)
    net.eval()
    fused = inference_copy(net)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in fused.modules())
    assert any(isinstance(m, torch.nn.BatchNorm2d) for m in net.modules())  # the original is left alone
    padded_inside = [m for m in fused.modules() if getattr(m, "padded_inside", False)]
    assert padded_inside and all(m.stride == (1, 1) for m in padded_inside)
    x = torch.rand(2, 3, 75, 75)
    with torch.no_grad():
        want, got = net(x, return_fine=True), fused(x, return_fine=True)
    assert got["features"].shape == want["features"].shape
    torch.testing.assert_close(got["features"], want["features"], rtol=1e-4, atol=1e-4)
    for a, b in zip(got["fine_features"], want["fine_features"]):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)
