from pathlib import Path

import pytest
import yaml

from algt.config import DEFAULTS, apply_overrides, load_config, save_config, total_steps

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


def test_the_default_config_builds_the_methods_model_and_overrides_reach_it():
    """The resolved default config, as ``algt train`` builds it, is the method's transformer
    (4 + 4 layers, c = 128, 10 queries, 8 heads, FFN 1024, dropout 0.1, polyline-20) on PSPNet +
    ResNet-50 (built here on a ResNet-18, which is 8 s faster to build); a ``model.*`` override
    changes the built model."""
    import torch

    from algt.models import build_criterion, build_model, build_postprocess

    assert {"seed", "model", "loss", "postprocess", "data", "train", "stages"} <= set(DEFAULTS)
    torch.set_num_threads(1)
    cfg = load_config(None)
    assert cfg["model"]["backbone"] == "pspnet+resnet50"
    model = build_model({**cfg["model"], "backbone": "resnet18"})
    layer = model.transformer.decoder[0]
    assert (len(model.transformer.encoder), len(model.transformer.decoder)) == (4, 4)
    assert tuple(model.query_embed.weight.shape) == (10, 128)
    assert (layer.self_attn.num_heads, layer.linear1.out_features, layer.dropout.p) == (8, 1024, 0.1)
    assert model.eval()(torch.rand(1, 3, 64, 64))["pred_points"].shape == (1, 10, 20, 2)
    post = build_postprocess(cfg)
    assert (post.p_min, post.d_max, post.aggregation) == (0.5, 8.0, "nearest")
    assert build_criterion(dict(cfg["loss"])).alpha == 5.0
    small = load_config(None, ["model.num_queries=7", "model.hidden_dim=24", "model.backbone=resnet18"])
    assert tuple(build_model(dict(small["model"])).query_embed.weight.shape) == (7, 24)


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


@pytest.mark.parametrize("override, message", [
    ("train.lr=abc", "train.lr must be a number, got 'abc'"),
    ("model.hidden_dim=abc", "model.hidden_dim must be an integer, got 'abc'"),
    ("data.train_dir=5", "data.train_dir must be a string or null, got 5"),
    ("train=5", "train must be a mapping, got 5"),
    ("train.threads=abc", "train.threads must be an integer, got 'abc'"),
    ("train.threads=-2", "train.threads must be >= 0, got -2"),
    ("data.batch_size=0", "data.batch_size must be >= 1, got 0"),
    ("postprocess.p_min=1.5", "postprocess.p_min must be in [0, 1], got 1.5"),
    ("postprocess.p_min=-0.1", "postprocess.p_min must be in [0, 1], got -0.1"),
    ("train.lr=0", "train.lr must be > 0, got 0.0"),
    ("train.lr=nan", "train.lr must be a finite number, got nan"),
    ("train.grad_clip=inf", "train.grad_clip must be a finite number, got inf"),
    ("data.stream=yes please", "data.stream must be true or false"),
    ("model.representation=spline", "model.representation must be one of polyline, bezier"),
    ("train.amp=fp8", "train.amp must be one of none, bf16, fp16"),
    ("data.augment=3", "data.augment must be a mapping"),
])
def test_override_types_and_ranges_name_key_and_override(override, message):
    with pytest.raises(ValueError) as info:
        load_config(None, [override])
    assert str(info.value).startswith(f"command line override {override!r}: ")
    assert message in str(info.value)


def test_file_values_are_checked_naming_the_file_they_come_from(tmp_path):
    (tmp_path / "base.yaml").write_text("train: {lr: abc}\n")
    (tmp_path / "top.yaml").write_text("base: base.yaml\nmodel: {hidden_dim: 8}\n")
    with pytest.raises(ValueError, match=r"base\.yaml: train\.lr must be a number, got 'abc'"):
        load_config(tmp_path / "top.yaml")
    (tmp_path / "s.yaml").write_text("stages: [{name: a, steps: 3, lr_scale: x}]\n")
    with pytest.raises(ValueError, match=r"s\.yaml: stage 'a': stages\.lr_scale must be a number"):
        load_config(tmp_path / "s.yaml")
    (tmp_path / "z.yaml").write_text("stages: [{name: a, steps: 0}]\n")
    with pytest.raises(ValueError, match=r"z\.yaml: the stages have 0 steps in all"):
        load_config(tmp_path / "z.yaml")
    (tmp_path / "l.yaml").write_text("stages: [{name: a, steps: 3, losses: {alpha: big}}]\n")
    with pytest.raises(ValueError, match=r"l\.yaml: stage 'a' losses: loss\.alpha must be a number"):
        load_config(tmp_path / "l.yaml")


def test_values_are_normalised_to_the_default_type():
    cfg = load_config(None, ["model.hidden_dim=64.0", "train.lr=1", "stages.0.steps=1e3"])
    assert cfg["model"]["hidden_dim"] == 64 and isinstance(cfg["model"]["hidden_dim"], int)
    assert cfg["train"]["lr"] == 1.0 and isinstance(cfg["train"]["lr"], float)
    with pytest.raises(ValueError, match="model.hidden_dim must be an integer, got 64.5"):
        load_config(None, ["model.hidden_dim=64.5"])
    with pytest.raises(ValueError, match="needs steps >= 0"):
        load_config(None, ["stages.0.steps=1.5"])


def test_yaml_1_1_exponent_strings_are_numbers(tmp_path):
    (tmp_path / "e.yaml").write_text("train: {lr: 1e-4, weight_decay: '2e-5'}\n")
    cfg = load_config(tmp_path / "e.yaml")
    assert cfg["train"]["lr"] == 1e-4 and cfg["train"]["weight_decay"] == 2e-5


def test_every_shipped_config_passes_the_checks():
    for path in CONFIGS.rglob("*.yaml"):
        load_config(path)


def _leaf_keys(section, prefix=""):
    for key, value in section.items():
        if isinstance(value, dict) and key != "losses":
            yield from _leaf_keys(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}"


def test_print_config_gives_every_key_its_value_meaning_and_default(capsys):
    from algt.cli import main
    from algt.config import MEANINGS

    keys = [k for k in _leaf_keys({k: v for k, v in DEFAULTS.items() if k != "stages"})]
    keys += [f"stages.{k}" for k in DEFAULTS["stages"][0]]
    assert all(MEANINGS.get(k) for k in keys), [k for k in keys if not MEANINGS.get(k)]
    assert main(["train", "--print-config", str(CONFIGS / "demo.yaml"), "train.lr=3e-4"]) == 0
    lines = capsys.readouterr().out.splitlines()
    # one line per key: "key: value  # meaning" (nested keys indented under their section)
    for key in keys:
        name = key.rsplit(".", 1)[-1]
        meaning = MEANINGS[key]
        assert any(line.lstrip(" -").startswith(f"{name}: ") and f"# {meaning}" in line for line in lines), key
    assert "  lr: 0.0003  # peak learning rate of the new layers (default: 0.0001)" in lines
    assert "  device: auto  # " + MEANINGS["train.device"] in lines  # the default: no "(default: ...)"
    assert "    steps: 3800  # optimisation steps of the stage (default: 1000)" in lines


def test_the_map_config_is_the_demo_trained_eight_times_as_long():
    demo, for_maps = load_config(CONFIGS / "demo.yaml"), load_config(CONFIGS / "demo-map.yaml")
    assert for_maps["stages"][0]["steps"] == 8 * demo["stages"][0]["steps"]
    for_maps["stages"][0]["steps"] = demo["stages"][0]["steps"]
    assert for_maps == demo  # docs/mapping.md compares the two models on that premise
