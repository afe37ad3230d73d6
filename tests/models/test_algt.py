import networkx as nx
import numpy as np
import pytest
import torch

from algt.config import DEFAULTS
from algt.graph.curves import encode_path, to_normalised
from algt.models import build_criterion, build_model, build_postprocess, num_control_points


TINY = {"backbone": "pspnet-r18", "input_size": 64, "feature_size": 4, "hidden_dim": 32, "enc_layers": 1,
        "dec_layers": 1, "num_queries": 4, "nheads": 4, "dim_feedforward": 64, "dropout": 0.0}


@pytest.mark.parametrize("representation,points,n_cp", [("polyline", None, 20), ("bezier", None, 11), ("bezier", 3, 4)])
def test_forward_shapes_and_ranges(representation, points, n_cp):
    torch.manual_seed(0)
    cfg = {**TINY, "representation": representation, "points": points}
    model = build_model(cfg)
    assert num_control_points(cfg) == n_cp and model.has_regressor
    out = model(torch.rand(2, 3, 128, 128))
    assert out["pred_logits"].shape == (2, 4)
    assert out["pred_points"].shape == (2, 4, n_cp, 2)
    # values: with the point head's last layer reduced to its bias, every image gets the points whose
    # logits the bias holds, laid out (query, control point, xy); likewise the existence logits
    known = torch.rand(n_cp, 2, generator=torch.Generator().manual_seed(1)) * 0.8 + 0.1
    last_points = [m for m in model.points_head.modules() if isinstance(m, torch.nn.Linear)][-1]
    last_exist = [m for m in model.exist_head.modules() if isinstance(m, torch.nn.Linear)][-1]
    with torch.no_grad():
        last_points.weight.zero_()
        last_points.bias.copy_(torch.logit(known).flatten())
        last_exist.weight.zero_()
        last_exist.bias.fill_(1.5)
    out = model(torch.rand(2, 3, 128, 128))
    torch.testing.assert_close(out["pred_points"], known.expand(2, 4, n_cp, 2))
    torch.testing.assert_close(out["pred_logits"], torch.full((2, 4), 1.5))
    assert out["context_mask"].shape == out["ego_mask"].shape == (2, 1, 64, 64)
    masks = model.forward_masks(torch.rand(2, 3, 128, 128))
    assert set(masks) == {"context_mask", "ego_mask"}


def test_backbone_without_regressor_gives_paths_only():
    model = build_model({**TINY, "backbone": "resnet18", "feature_size": None})
    out = model(torch.rand(2, 3, 64, 64))
    assert set(out) == {"pred_logits", "pred_points"} and not model.has_regressor
    with pytest.raises(ValueError, match="no ego-lane regressor"):
        model.forward_masks(torch.rand(1, 3, 64, 64))


def test_bad_images_and_config_keys_are_clear_errors():
    model = build_model(TINY)
    with pytest.raises(ValueError, match=r"\(B, 3, H, W\)"):
        model(torch.rand(1, 4, 64, 64))
    with pytest.raises(ValueError, match="float"):
        model(torch.zeros(1, 3, 64, 64, dtype=torch.uint8))
    with pytest.raises(ValueError, match="num_querys"):
        build_model({"num_querys": 5})
    with pytest.raises(ValueError, match="representation"):
        build_postprocess({"model": {"representation": "spline"}})
    assert "backbone" in DEFAULTS["model"] and DEFAULTS["model"]["num_queries"] == 10


def test_regressor_freezing_survives_train_mode():
    model = build_model(TINY)
    model.set_regressor_trainable(False)
    model.train()
    regressor = model.backbone.regressor
    assert not regressor.training and model.transformer.training
    assert not any(p.requires_grad for p in regressor.parameters())
    out = model(torch.rand(1, 3, 64, 64))
    build_criterion({"mask_weight": 0})(out, [{"points": torch.rand(2, 20, 2)}])["loss"].backward()
    assert model.input_proj.weight.grad is not None
    model.set_regressor_trainable(True)
    assert regressor.training and all(p.requires_grad for p in regressor.parameters())


def test_postprocess_gives_graphs_in_roi_pixels():
    outputs = {"pred_logits": torch.tensor([[5.0, -5.0], [-5.0, -5.0]]),
               "pred_points": torch.stack([torch.linspace(0.9, 0.1, 20)] * 2, dim=1).expand(2, 2, 20, 2) * 0.5 + 0.25}
    results = build_postprocess({"postprocess": {"p_min": 0.5}})(outputs)
    assert len(results) == 2
    first, second = results
    assert first["points"].shape == (2, 20, 2) and np.allclose(first["points"][0, 0], [0.7 * 256] * 2)
    assert first["scores"][0] > 0.99 and first["scores"][1] < 0.01
    assert isinstance(first["graph"], nx.DiGraph) and first["graph"].number_of_nodes() > 1
    pos = np.array([first["graph"].nodes[n]["pos"] for n in first["graph"]])
    assert pos.min() >= 0.25 * 256 - 1e-6 and pos.max() <= 0.75 * 256 + 1e-6
    assert second["graph"].number_of_nodes() == 0  # nothing above p_min
    kept = build_postprocess({"postprocess": {"p_min": 0.5, "p_rel": 1.0}})(outputs)[1]
    assert kept["graph"].number_of_nodes() > 1  # p_rel 1: the image's best path, however unsure

    bezier = build_postprocess({"model": {"representation": "bezier"}, "postprocess": {"curve_samples": 7}})(
        {"pred_logits": torch.ones(1, 1), "pred_points": torch.rand(1, 1, 4, 2)})[0]
    assert bezier["points"].shape == (1, 7, 2)


def test_tiny_model_fits_one_sample():
    """The path predictor fits one fixed sample in 50 steps: the matched path lands on the GT."""
    torch.manual_seed(0)
    model = build_model({**TINY, "backbone": "resnet18", "feature_size": None, "input_size": 32})
    gt_px = np.array([[128.0, 255.0], [128.0, 150.0], [180.0, 60.0]])
    target = {"points": torch.tensor(to_normalised(encode_path(gt_px, "polyline", 20)), dtype=torch.float32)[None]}
    model.backbone.requires_grad_(False)  # the path predictor alone must fit; keeps the test fast
    criterion = build_criterion()
    optimiser = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=3e-3)
    images = torch.rand(2, 3, 32, 32)
    losses = []
    for _ in range(50):
        out = model(images)
        loss = criterion(out, [target, target])["loss"]
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        losses.append(float(loss.detach()))
    assert losses[-1] < 0.1 * losses[0]
    matched = criterion.matcher(out, [target, target])[0][0]
    error_px = (out["pred_points"][0, matched[0]] - target["points"][0]).norm(dim=-1).mean() * 256
    assert error_px < 10.0  # pixels of the 256 px ROI; the untrained model is ~60 px off


def test_input_crop_views_the_context_centre():
    from algt.data.view import model_view

    torch.manual_seed(0)
    model = build_model({**TINY, "backbone": "resnet18", "feature_size": None, "input_crop": 256,
                         "input_size": 64}).eval()
    context = torch.rand(2, 3, 512, 512)
    view = model_view(context, 256, 64)
    assert view.shape == (2, 3, 64, 64)
    # the model's own view of the context, and the same view made beforehand, give the same output
    with torch.no_grad():
        a, b = model(context), model(view)
    torch.testing.assert_close(a["pred_points"], b["pred_points"])
    # only the central 256 px matter: changing the outside margin changes nothing
    outside = context.clone()
    outside[..., :100, :] = 0.0
    with torch.no_grad():
        torch.testing.assert_close(model(outside)["pred_logits"], a["pred_logits"])
    assert torch.equal(model_view(context, 256, None), context[..., 128:384, 128:384])


def test_aux_loss_decodes_every_decoder_layer():
    torch.manual_seed(0)
    cfg = {**TINY, "backbone": "resnet18", "feature_size": None, "dec_layers": 3, "aux_loss": True}
    model = build_model(cfg)
    out = model(torch.rand(2, 3, 64, 64))
    assert len(out["aux_outputs"]) == 2
    assert all(a["pred_points"].shape == out["pred_points"].shape for a in out["aux_outputs"])
    gt = torch.tensor(to_normalised(encode_path(np.array([[128.0, 255.0], [128.0, 0.0]]), "polyline", 20)),
                     dtype=torch.float32)[None]
    targets = [{"points": gt}, {"points": gt[:0]}]
    criterion = build_criterion({"alpha": 2.0, "beta": 1.0, "mask_weight": 0.0})
    losses = criterion(out, targets)
    assert {"loss_points_0", "loss_exist_0", "loss_points_1", "loss_exist_1"} <= set(losses)
    # each decoder layer scored on its own, as if it were the last, with the same weights
    per_layer = [criterion({"pred_logits": o["pred_logits"], "pred_points": o["pred_points"]}, targets)["loss"]
                 for o in [out] + out["aux_outputs"]]
    torch.testing.assert_close(losses["loss"], sum(per_layer))
    losses["loss"].backward()
    assert model.query_embed.weight.grad is not None
    assert "aux_outputs" not in model.eval()(torch.rand(1, 3, 64, 64))  # inference decodes the last layer only


def test_anchor_queries_start_on_their_reference_paths_and_learn_offsets():
    from algt.models.anchors import anchor_points, reference_paths

    anchors = anchor_points("border", 6)
    assert anchors.shape == (6, 2)
    # on the left, top and right borders (inset 0.02), none on the bottom next to the ego
    on_border = (anchors[:, 0] - 0.02).abs().lt(1e-6) | (anchors[:, 1] - 0.02).abs().lt(1e-6) | \
        (anchors[:, 0] - 0.98).abs().lt(1e-6)
    assert bool(on_border.all()) and float(anchors[:, 1].max()) < 0.98
    ref = reference_paths(anchors, 5)
    assert torch.allclose(ref[:, 0], torch.tensor([128 / 256, 255 / 256]).expand(6, 2))
    assert torch.allclose(ref[:, -1], anchors)

    torch.manual_seed(0)
    cfg = {**TINY, "backbone": "resnet18", "feature_size": None, "num_queries": 6, "points": 5, "anchors": "border"}
    model = build_model(cfg)
    out = model(torch.rand(2, 3, 64, 64))
    assert torch.allclose(out["pred_points"], ref.clamp(1e-3, 1 - 1e-3).expand(2, 6, 5, 2), atol=1e-5)
    assert torch.equal(out["anchor_points"], anchors)
    # one optimiser step moves the points off the reference: the head's last layer is not frozen at 0
    criterion = build_criterion({"alpha": 5.0, "mask_weight": 0.0, "match_anchor": 1.0})
    loss = criterion(out, [{"points": torch.rand(2, 5, 2)}, {"points": torch.rand(1, 5, 2)}])["loss"]
    torch.optim.SGD(model.parameters(), lr=0.1).zero_grad()
    loss.backward()
    torch.optim.SGD(model.parameters(), lr=0.1).step()
    assert not torch.allclose(model(torch.rand(2, 3, 64, 64))["pred_points"], out["pred_points"], atol=1e-4)
    with pytest.raises(ValueError, match="model.anchors"):
        build_model({**cfg, "anchors": "grid"})


def test_path_existence_features_read_the_features_under_the_predicted_path():
    torch.manual_seed(0)
    cfg = {**TINY, "backbone": "resnet18", "feature_size": None, "num_queries": 6, "points": 5,
           "anchors": "border", "exist_features": "path", "input_crop": 256}
    model = build_model(cfg).eval()
    # ROI fractions 0, 0.5, 1 land on the first, middle and last column of a view covering the ROI
    src = torch.linspace(0, 1, 8).view(1, 1, 1, 8).expand(1, 1, 8, 8).contiguous()
    points = torch.tensor([[0.0, 0.5], [0.5, 0.5], [1.0, 0.5]]).view(1, 1, 3, 1, 2)
    assert torch.allclose(model._sample_along(src, points).mean(-1).flatten(), torch.tensor([0.0, 0.5, 1.0]), atol=1e-6)
    # a whole 512 context view: the ROI is its central half
    model.input_crop = None
    assert torch.allclose(model._sample_along(src, points).mean(-1).flatten(), torch.tensor([0.25, 0.5, 0.75]), atol=0.07)
    model.input_crop = 256
    # at initialisation every query lies on its straight reference path: queries with different
    # anchors read different features
    images = torch.rand(1, 3, 64, 64)
    src = model.input_proj(model.backbone(model._prepare(images))["features"])
    path = model._sample_along(src, model(images)["pred_points"][None]).mean(-1)  # (1, 1, Q, c)
    assert path.shape == (1, 1, 6, cfg["hidden_dim"])
    assert not torch.allclose(path[0, 0, 0], path[0, 0, -1])  # different paths, different features
    with pytest.raises(ValueError, match="exist_features"):
        build_model({**cfg, "exist_features": "image"})


def test_query_groups_train_independent_sets_and_decode_group_0():
    # the comparisons run in train mode (the regressor's dropout reseeded before every forward)
    cfg = {**TINY, "anchors": "border", "aux_loss": True, "dec_layers": 2}
    torch.manual_seed(0)
    grouped = build_model({**cfg, "query_groups": 3}).train()
    single = build_model(cfg).train()
    state = grouped.state_dict()
    state["query_embed.weight"] = state["query_embed.weight"][:4]
    single.load_state_dict(state)
    images = torch.rand(2, 3, 128, 128)

    def run(model):
        torch.manual_seed(1)
        return model(images)

    out = run(grouped)
    assert out["pred_logits"].shape == (2, 12) and out["pred_points"].shape == (2, 12, 20, 2)
    assert out["query_groups"] == 3 and out["anchor_points"].shape == (12, 2)
    assert out["aux_outputs"][0]["pred_logits"].shape == (2, 12)
    # group 0 is exactly the single-group model: the other groups are invisible to it (masked self-attention)
    alone = run(single)
    torch.testing.assert_close(out["pred_logits"][:, :4], alone["pred_logits"])
    torch.testing.assert_close(out["pred_points"][:, :4], alone["pred_points"])
    with torch.no_grad():
        grouped.query_embed.weight[4:] += 5.0
    moved = run(grouped)
    torch.testing.assert_close(moved["pred_logits"][:, :4], out["pred_logits"][:, :4])
    assert not torch.allclose(moved["pred_logits"][:, 4:], out["pred_logits"][:, 4:])
    grouped.eval()
    assert grouped(images)["pred_logits"].shape == (2, 4)  # inference: group 0 only
    with pytest.raises(ValueError, match="query_groups"):
        build_model({**cfg, "query_groups": 0})


def test_query_group_losses_are_the_mean_of_each_group_matched_alone():
    torch.manual_seed(0)
    targets = [{"points": torch.rand(2, 5, 2)}, {"points": torch.rand(1, 5, 2)}]
    groups = [{"pred_logits": torch.randn(2, 4), "pred_points": torch.rand(2, 4, 5, 2)} for _ in range(3)]
    joined = {"pred_logits": torch.cat([g["pred_logits"] for g in groups], 1),
              "pred_points": torch.cat([g["pred_points"] for g in groups], 1), "query_groups": 3}
    criterion = build_criterion({"alpha": 2.0, "beta": 1.0, "mask_weight": 0})
    each = [criterion(g, targets) for g in groups]
    together = criterion(joined, targets)
    for name in ("loss_points", "loss_exist", "loss"):
        assert together[name].item() == pytest.approx(sum(e[name].item() for e in each) / 3, rel=1e-6)
    assert together["exist_prior"].item() == pytest.approx(each[0]["exist_prior"].item(), rel=1e-6)


def test_mask_head_predicts_both_lane_masks_and_the_criterion_trains_them():
    torch.manual_seed(0)
    cfg = {**TINY, "backbone": "resnet18", "feature_size": 4, "mask_head": True}
    model = build_model(cfg).train()
    out = model(torch.rand(2, 3, 64, 64))
    assert out["context_mask"].shape == out["ego_mask"].shape == (2, 1, 16, 16)  # 4x the 4x4 grid
    # the pixel shuffle: the 1x1 conv's channel 2*(4*i+j)+1 ... lands at offset (i, j) of each cell of the ego mask
    last = model.mask_head.body[2]
    with torch.no_grad():
        last.weight.zero_()
        last.bias.copy_(torch.arange(32, dtype=torch.float32))
    masks = model(torch.rand(1, 3, 64, 64))
    assert masks["context_mask"][0, 0, :4, :4].flatten().tolist() == list(range(16))
    assert masks["ego_mask"][0, 0, 4:8, 8:12].flatten().tolist() == list(range(16, 32))
    targets = [{"points": torch.rand(1, 20, 2), "sdf_context": torch.rand(64, 64), "sdf_ego_context": torch.rand(64, 64)}]
    fresh = build_model(cfg).train()
    losses = build_criterion({"mask_weight": 1.0})(fresh(torch.rand(1, 3, 64, 64)), targets)
    assert {"loss_context_mask", "loss_ego_mask"} <= set(losses)
    losses["loss_ego_mask"].backward()  # the dense loss reaches the features the transformer reads
    assert fresh.mask_head.body[0].weight.grad.abs().sum() > 0
    assert fresh.input_proj.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="mask_head"):
        build_model({**TINY, "mask_head": True})  # the pspnet regressor predicts the masks itself
    with pytest.raises(ValueError, match="mask_head"):
        build_model({**cfg, "mask_head": False, "exist_features": "mask"})


def test_mask_existence_features_are_the_ego_mask_under_the_predicted_points():
    torch.manual_seed(0)
    cfg = {**TINY, "backbone": "resnet18", "feature_size": 4, "mask_head": True, "exist_features": "mask",
           "points": 5, "anchors": "border", "input_crop": 256}
    model = build_model(cfg).eval()
    assert model.exist_head[0].in_features == cfg["hidden_dim"] + 5
    # existence reads only the mask part: zero the query part of its first layer, then an ego mask of
    # a constant logit m gives every query the same logit, which moves with m
    first = model.exist_head[0]
    with torch.no_grad():
        first.weight[:, : cfg["hidden_dim"]] = 0
    last = model.mask_head.body[2]
    logits = []
    for m in (-3.0, 3.0):
        with torch.no_grad():
            last.weight.zero_()
            last.bias.fill_(m)
        logits.append(model(torch.rand(1, 3, 64, 64))["pred_logits"])
        assert torch.allclose(logits[-1], logits[-1][0, 0].expand_as(logits[-1]), atol=1e-6)
    assert not torch.allclose(logits[0], logits[1])
