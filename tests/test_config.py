from pathlib import Path

import pytest
import yaml

from algt.config import DEFAULTS, apply_overrides, load_config, save_config, total_steps

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_defaults_hold_every_section_and_the_model_keys():
    from algt.models import MODEL_DEFAULTS

    assert {"seed", "model", "loss", "postprocess", "data", "train", "stages"} <= set(DEFAULTS)
    for key in MODEL_DEFAULTS:
        if key not in ("loss", "postprocess"):
            assert key in DEFAULTS["model"]


def test_yaml_and_overrides_update_defaults(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("model: {hidden_dim: 48}\ntrain: {lr: 0.001}\n"
                    "stages: [{name: a, steps: 3}, {name: b, steps: 4, losses: {mask_weight: 0.0}}]\n")
    cfg = load_config(path, ["model.hidden_dim=64", "train.amp=bf16", "stages.1.steps=7", "data.stream=true"])
    assert cfg["model"]["hidden_dim"] == 64 and cfg["train"]["lr"] == 0.001
    assert cfg["train"]["amp"] == "bf16" and cfg["data"]["stream"] is True
    assert [s["steps"] for s in cfg["stages"]] == [3, 7] and total_steps(cfg) == 10
    assert cfg["stages"][1]["losses"] == {"mask_weight": 0.0}
    assert cfg["stages"][0]["freeze_regressor"] is False  # stage defaults filled in
    assert cfg["data"]["batch_size"] == DEFAULTS["data"]["batch_size"]


def test_base_chain(tmp_path):
    (tmp_path / "a.yaml").write_text("model: {hidden_dim: 48, num_queries: 7}\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\nmodel: {hidden_dim: 16}\n")
    cfg = load_config(tmp_path / "b.yaml")
    assert cfg["model"]["hidden_dim"] == 16 and cfg["model"]["num_queries"] == 7


def test_unknown_key_names_key_and_file(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("model: {hidden_dims: 48}\n")
    with pytest.raises(ValueError, match=r"bad\.yaml.*model\.hidden_dims"):
        load_config(path)
    with pytest.raises(ValueError, match=r"command line.*train\.lrr"):
        load_config(None, ["train.lrr=3"])
    with pytest.raises(ValueError, match="unknown stage key 'step'"):
        path.write_text("stages: [{name: a, step: 3}]\n")
        load_config(path)
    with pytest.raises(ValueError, match="unknown loss key 'gamma'"):
        path.write_text("stages: [{name: a, steps: 3, losses: {gamma: 1}}]\n")
        load_config(path)
    with pytest.raises(ValueError, match="key=value"):
        apply_overrides(dict(DEFAULTS), ["train.lr"])
    with pytest.raises(FileNotFoundError, match="missing.yaml"):
        load_config(tmp_path / "missing.yaml")


def test_saved_config_reloads_identically(tmp_path):
    cfg = load_config(CONFIGS / "paper" / "bezier.yaml")
    save_config(cfg, tmp_path / "config.yaml")
    assert yaml.safe_load((tmp_path / "config.yaml").read_text()) == cfg
    assert load_config(tmp_path / "config.yaml") == cfg


def test_paper_configs_cover_the_ablation_table():
    rows = {p.stem: load_config(p) for p in (CONFIGS / "paper").glob("*.yaml")}
    m = {name: c["model"] for name, c in rows.items()}
    assert m["default"]["backbone"] == "pspnet+resnet50" and m["default"]["representation"] == "polyline"
    arch = lambda c: (c["enc_layers"], c["dec_layers"], c["hidden_dim"], c["num_queries"])  # noqa: E731
    assert arch(m["default"]) == (4, 4, 128, 10)
    assert {arch(c) for c in m.values()} >= {(1, 1, 64, 10), (2, 2, 128, 20), (4, 4, 128, 10)}
    assert {c["backbone"] for c in m.values()} >= {"resnet50", "vit_b_16", "pspnet", "pspnet+resnet50"}
    assert m["bezier"]["representation"] == "bezier" and m["bezier"]["points"] == 10
