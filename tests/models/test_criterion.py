import math

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from algt.models import build_criterion
from algt.models.criterion import SetCriterion
from algt.models.matcher import HungarianMatcher



def fixed_batch(seed=0, n_cp=6):
    g = torch.Generator().manual_seed(seed)
    targets = [
        {"points": torch.rand(3, n_cp, 2, generator=g), "sdf_context": torch.rand(32, 32, generator=g),
         "sdf_ego_context": torch.rand(32, 32, generator=g)},
        {"points": torch.zeros(0, n_cp, 2), "sdf_context": torch.rand(32, 32, generator=g),
         "sdf_ego_context": torch.rand(32, 32, generator=g)},
    ]
    return targets


def test_loss_decreases_on_a_fixed_batch():
    torch.manual_seed(0)
    targets = fixed_batch()
    logits = torch.zeros(2, 5, requires_grad=True)
    raw_points = torch.randn(2, 5, 6, 2, requires_grad=True)
    masks = torch.zeros(2, 2, 1, 16, 16, requires_grad=True)  # masks at a smaller size than the targets
    criterion = build_criterion({"alpha": 5.0, "beta": 1.0, "mask_weight": 1.0})
    optimiser = torch.optim.Adam([logits, raw_points, masks], lr=0.1)
    history = []
    for _ in range(20):
        outputs = {"pred_logits": logits, "pred_points": raw_points.sigmoid(),
                   "context_mask": masks[0], "ego_mask": masks[1]}
        losses = criterion(outputs, targets)
        optimiser.zero_grad()
        losses["loss"].backward()
        optimiser.step()
        history.append({k: float(v.detach()) for k, v in losses.items()})
    assert set(losses) == {"loss", "loss_points", "loss_exist", "loss_context_mask", "loss_ego_mask", "exist_prior"}
    first, last = history[0], history[-1]
    assert last["loss_points"] < 0.3 * first["loss_points"]
    assert last["loss_exist"] < 0.5 * first["loss_exist"]
    assert last["loss_context_mask"] < first["loss_context_mask"] and last["loss_ego_mask"] < first["loss_ego_mask"]
    assert last["loss"] < first["loss"]
    assert torch.sigmoid(logits[1]).max() < 0.5  # the image without GT learns "no path"


def test_total_is_the_weighted_sum_and_zero_weights_skip_terms():
    """Every term and the total by hand: image 0 has one GT path, query 1 is the close one (the
    matching is unambiguous); image 1 has none; the masks are at the targets' size."""
    g = torch.Generator().manual_seed(2)
    gt = torch.tensor([[[0.2, 0.9], [0.3, 0.5], [0.4, 0.1]]])
    points = torch.rand(2, 2, 3, 2, generator=g)
    points[0, 1] = gt[0] + 0.05
    targets = [{"points": gt, "sdf_context": torch.rand(8, 8, generator=g), "sdf_ego_context": torch.rand(8, 8, generator=g)},
               {"points": gt[:0], "sdf_context": torch.rand(8, 8, generator=g), "sdf_ego_context": torch.rand(8, 8, generator=g)}]
    outputs = {"pred_logits": torch.tensor([[0.3, -0.2], [1.0, -1.5]]), "pred_points": points,
               "context_mask": torch.randn(2, 1, 8, 8, generator=g), "ego_mask": torch.randn(2, 1, 8, 8, generator=g)}
    losses = SetCriterion(HungarianMatcher(2.0, 1.0), alpha=2.0, beta=3.0, mask_weight=0.5)(outputs, targets)
    points_by_hand = 0.05 ** 2  # every coordinate of the matched query 0.05 off
    exist_by_hand = float(np.mean([math.log1p(math.exp(0.3)), math.log1p(math.exp(0.2)),
                                   math.log1p(math.exp(1.0)), math.log1p(math.exp(-1.5))]))  # -log(1 - p), -log p
    masks_by_hand = []
    for key, target in (("context_mask", "sdf_context"), ("ego_mask", "sdf_ego_context")):
        x, y = outputs[key].double(), torch.stack([t[target] for t in targets])[:, None].double()
        masks_by_hand.append(float((torch.log1p(torch.exp(-x.abs())) + x.clamp(min=0) - x * y).mean()))
    assert losses["loss_points"].item() == pytest.approx(points_by_hand, rel=1e-4)
    assert losses["loss_exist"].item() == pytest.approx(exist_by_hand, rel=1e-5)
    assert losses["loss_context_mask"].item() == pytest.approx(masks_by_hand[0], rel=1e-5)
    assert losses["loss_ego_mask"].item() == pytest.approx(masks_by_hand[1], rel=1e-5)
    total = 2.0 * points_by_hand + 3.0 * exist_by_hand + 0.5 * sum(masks_by_hand)
    assert losses["loss"].item() == pytest.approx(total, rel=1e-5)

    masks_only = build_criterion({"alpha": 0, "beta": 0})(outputs, targets)
    assert set(masks_only) == {"loss", "loss_context_mask", "loss_ego_mask"}
    paths_only = build_criterion({"mask_weight": 0})(outputs, targets)
    assert set(paths_only) == {"loss", "loss_points", "loss_exist", "exist_prior"}
    no_sdf = [{"points": t["points"]} for t in targets]
    assert set(build_criterion()(outputs, no_sdf)) == {"loss", "loss_points", "loss_exist", "exist_prior"}
    with pytest.raises(ValueError, match="nothing to compute"):
        build_criterion({"alpha": 0, "beta": 0})(outputs, no_sdf)


def test_batch_without_any_gt_gives_finite_losses_and_gradients():
    logits = torch.randn(2, 4, requires_grad=True)
    points = torch.rand(2, 4, 3, 2, requires_grad=True)
    targets = [{"points": torch.zeros(0, 3, 2)}, {"points": torch.zeros(0, 3, 2)}]
    losses = build_criterion()({"pred_logits": logits, "pred_points": points}, targets)
    assert losses["loss_points"] == 0
    assert torch.isclose(losses["loss_exist"], F.binary_cross_entropy_with_logits(logits, torch.zeros(2, 4)))
    losses["loss"].backward()
    assert torch.isfinite(logits.grad).all() and points.grad is not None


def test_unknown_loss_key_is_named():
    with pytest.raises(ValueError, match="gamma"):
        build_criterion({"gamma": 1.0})


def test_existence_diagnostics_prior_and_layer_agreement():
    from algt.models.criterion import SetCriterion
    from algt.models.matcher import HungarianMatcher

    torch.manual_seed(0)
    gt = [{"points": torch.rand(k, 4, 2)} for k in (1, 2)]
    last = {"pred_logits": torch.randn(2, 5), "pred_points": torch.rand(2, 5, 4, 2)}
    same = {"pred_logits": last["pred_logits"].clone(), "pred_points": last["pred_points"].clone()}
    permuted = {"pred_logits": last["pred_logits"][:, [1, 2, 3, 4, 0]], "pred_points": last["pred_points"][:, [1, 2, 3, 4, 0]]}
    criterion = SetCriterion(HungarianMatcher(1.0, 0.0), alpha=1.0, beta=1.0, mask_weight=0.0)
    p = 3 / 10  # 3 GT paths over 2 x 5 queries
    for aux, agree in ((same, 1.0), (permuted, 0.0)):
        out = criterion({**last, "aux_outputs": [aux]}, gt)
        assert out["exist_prior"].item() == pytest.approx(-(p * math.log(p) + (1 - p) * math.log(1 - p)))
        assert out["match_agree"].item() == agree
        # an aux layer holding the same set of queries doubles the loss; the diagnostics add nothing
        assert out["loss"].item() == pytest.approx(2 * criterion(last, gt)["loss"].item(), rel=1e-6)


def test_noobject_weight_is_a_weighted_mean_of_the_existence_bce():
    torch.manual_seed(1)
    gt = [{"points": torch.rand(1, 4, 2)}]
    out = {"pred_logits": torch.randn(1, 4), "pred_points": torch.rand(1, 4, 4, 2)}
    (q,), _ = HungarianMatcher(1.0, 1.0)(out, gt)[0]
    target = torch.zeros(1, 4)
    target[0, q] = 1.0
    bce = F.binary_cross_entropy_with_logits(out["pred_logits"], target, reduction="none")[0]
    by_hand = (bce[q] + 0.1 * (bce.sum() - bce[q])) / (1 + 0.1 * 3)
    weighted = build_criterion({"mask_weight": 0, "noobject_weight": 0.1})(out, gt)["loss_exist"]
    assert weighted.item() == pytest.approx(by_hand.item(), rel=1e-6)
    assert build_criterion({"mask_weight": 0})(out, gt)["loss_exist"].item() == pytest.approx(bce.mean().item(), rel=1e-6)


def test_loss_points_is_the_mse_of_the_matched_points_by_hand():
    gt = torch.tensor([[[0.2, 0.9], [0.3, 0.5]]])  # one GT path, 2 points
    points = torch.tensor([[[[0.9, 0.9], [0.9, 0.1]], [[0.25, 0.8], [0.3, 0.4]]]])  # query 1 is the close one
    out = {"pred_logits": torch.zeros(1, 2), "pred_points": points}
    losses = build_criterion({"alpha": 1.0, "beta": 1.0, "mask_weight": 0})(out, [{"points": gt}])
    by_hand = ((0.25 - 0.2) ** 2 + (0.8 - 0.9) ** 2 + 0.0 ** 2 + (0.4 - 0.5) ** 2) / 4
    assert losses["loss_points"].item() == pytest.approx(by_hand, rel=1e-6)
    assert losses["loss_exist"].item() == pytest.approx(math.log(2), rel=1e-6)  # logits 0 for target 1 and 0


def test_loss_points_l1_is_the_mean_absolute_error_by_hand():
    gt = torch.tensor([[[0.2, 0.9], [0.3, 0.5]]])
    points = torch.tensor([[[[0.9, 0.9], [0.9, 0.1]], [[0.25, 0.8], [0.3, 0.4]]]])
    out = {"pred_logits": torch.zeros(1, 2), "pred_points": points}
    losses = build_criterion({"alpha": 1.0, "mask_weight": 0, "points_loss": "l1"})(out, [{"points": gt}])
    assert losses["loss_points"].item() == pytest.approx((0.05 + 0.1 + 0.0 + 0.1) / 4, rel=1e-6)
    with pytest.raises(ValueError, match="points_loss"):
        build_criterion({"points_loss": "huber"})


def test_ignore_radius_drops_near_duplicates_of_a_gt_path_from_the_existence_bce():
    # one GT path along x = 0.5; query 0 lies on it (matched), query 1 is 4 px off at every point
    # (a near-duplicate), query 2 is 4 px off except one point 20 px off, query 3 is far away
    ys = torch.linspace(0.9, 0.1, 5)
    gt = torch.stack([torch.full_like(ys, 0.5), ys], -1)[None]  # (1, 5, 2)
    px = 1.0 / 256
    far_point = gt[0].clone()
    far_point[:, 0] += 4 * px
    far_point[2, 0] += 16 * px
    points = torch.stack([gt[0], gt[0] + torch.tensor([4 * px, 0.0]), far_point, gt[0] * 0 + 0.05])[None]
    out = {"pred_logits": torch.tensor([[2.0, 1.0, 0.5, -1.0]]), "pred_points": points}
    bce = F.binary_cross_entropy_with_logits(out["pred_logits"][0], torch.tensor([1.0, 0.0, 0.0, 0.0]),
                                             reduction="none")
    cfg = {"alpha": 1.0, "beta": 1.0, "mask_weight": 0}
    plain = build_criterion(cfg)(out, [{"points": gt}])["loss_exist"]
    ignoring = build_criterion({**cfg, "ignore_radius": 6.0})(out, [{"points": gt}])["loss_exist"]
    assert plain.item() == pytest.approx(bce.mean().item(), rel=1e-6)
    assert ignoring.item() == pytest.approx((bce[0] + bce[2] + bce[3]).item() / 3, rel=1e-6)  # query 1 left out
    wide = build_criterion({**cfg, "ignore_radius": 21.0})(out, [{"points": gt}])["loss_exist"]
    assert wide.item() == pytest.approx((bce[0] + bce[3]).item() / 2, rel=1e-6)
    with pytest.raises(ValueError, match="ignore_radius"):
        SetCriterion(HungarianMatcher(1.0, 1.0), ignore_radius=-1.0)
