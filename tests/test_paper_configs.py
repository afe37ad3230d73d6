"""configs/paper/: each file is the variant of the method's tables that its name says.

The ablation table's rows are run on the PSPNet-only model (its rows "Polyline", "PSPNet" and
"(4,4,128,10)" carry identical figures); PSPNet + ResNet-50 is the model of the test-set table.
Each ablation row changes one thing of that base model.
"""

from pathlib import Path

import pytest

from algt.config import load_config

PAPER = Path(__file__).resolve().parents[1] / "configs" / "paper"
ARCH_KEYS = ("enc_layers", "dec_layers", "hidden_dim", "num_queries")


def _cfg(name: str) -> dict:
    return load_config(PAPER / name)


def _diff(a: dict, b: dict, prefix: str = "") -> set[str]:
    """Dotted keys whose values differ between two resolved configs."""
    keys = set()
    for k in set(a) | set(b):
        if isinstance(a.get(k), dict) and isinstance(b.get(k), dict):
            keys |= _diff(a[k], b[k], f"{prefix}{k}.")
        elif a.get(k) != b.get(k):
            keys.add(f"{prefix}{k}")
    return keys


def test_the_test_set_model_is_pspnet_plus_resnet50():
    cfg = _cfg("default.yaml")
    assert cfg["model"]["backbone"] == "pspnet+resnet50"
    assert [s["name"] for s in cfg["stages"]] == ["regressor", "paths"]


@pytest.mark.parametrize("name", ["ablation.yaml", "polyline.yaml", "backbone-pspnet.yaml", "arch-4-4-128-10.yaml"])
def test_the_three_identical_ablation_rows_are_the_pspnet_only_base_model(name):
    base = _cfg("ablation.yaml")
    assert base["model"]["backbone"] == "pspnet"
    assert _diff(_cfg(name), base) == set()
    assert _diff(base, _cfg("default.yaml")) == {"model.backbone"}


@pytest.mark.parametrize("name, arch", [("arch-1-1-64-10.yaml", (1, 1, 64, 10)), ("arch-2-2-128-20.yaml", (2, 2, 128, 20)),
                                        ("arch-4-4-128-10.yaml", (4, 4, 128, 10))])
def test_an_architecture_row_changes_only_n_enc_n_dec_c_n_q(name, arch):
    cfg, base = _cfg(name), _cfg("ablation.yaml")
    assert tuple(cfg["model"][k] for k in ARCH_KEYS) == arch
    assert _diff(cfg, base) <= {f"model.{k}" for k in ARCH_KEYS}


@pytest.mark.parametrize("name, changed", [
    ("bezier.yaml", {"model.representation", "model.points"}),
    ("backbone-pspnet+resnet50.yaml", {"model.backbone"}),
    ("backbone-resnet50.yaml", {"model.backbone", "stages"}),
    ("backbone-vit_b_16.yaml", {"model.backbone", "stages"}),
])
def test_other_ablation_rows_change_one_thing_of_the_base_model(name, changed):
    cfg, base = _cfg(name), _cfg("ablation.yaml")
    assert _diff(cfg, base) == changed
    if "stages" in changed:  # no regressor: its stage goes, the path stage keeps its length
        assert [s["steps"] for s in cfg["stages"]] == [base["stages"][1]["steps"]]
        assert cfg["stages"][0]["losses"] == {"mask_weight": 0.0}


def test_no_paper_config_calls_default_yaml_the_ablation_default():
    for path in PAPER.glob("*.yaml"):
        text = path.read_text().lower()
        assert "= the paper default" not in text, path.name


def test_the_mask_variant_adds_only_the_mask_head_to_the_resnet50_row():
    cfg, row = _cfg("backbone-resnet50+mask.yaml"), _cfg("backbone-resnet50.yaml")
    assert _diff(cfg, row) == {"model.mask_head", "model.exist_features", "stages"}
    assert cfg["model"]["mask_head"] is True and cfg["model"]["exist_features"] == "mask"
    assert [s["steps"] for s in cfg["stages"]] == [s["steps"] for s in row["stages"]]
    assert cfg["stages"][0]["losses"] == {"mask_weight": 1.0}


def test_the_refine_variant_adds_only_the_point_refinement_to_the_mask_variant():
    cfg, mask = _cfg("backbone-resnet50+mask+refine.yaml"), _cfg("backbone-resnet50+mask.yaml")
    assert _diff(cfg, mask) == {"model.refine_points"} and cfg["model"]["refine_points"] is True
    from algt.models import build_model

    model = build_model({**cfg["model"], "pretrained": False})
    assert [p.in_channels for p in model.refiner.project] == [256, 512]  # ResNet-50 layer1, layer2
