"""algt.paper / algt paper-tables: the plan of the method's tables, and a whole (tiny) run of it."""

from __future__ import annotations

import json
import math
import shutil

import pytest

from algt import paper
from algt.cli import main
from algt.paper import ABLATION_ROWS, TEST_ROWS, build_plan, run_plan
from urbanlanegraph_city import make_city


def _raw_root(tmp_path, splits=("train", "eval")):
    root = tmp_path / "raw"
    for split in splits:
        (root / "paloalto" / "tiles" / split).mkdir(parents=True)
    return root


def test_plan_has_9_ablation_rows_in_7_trainings_and_the_test_row_on_the_fused_model(tmp_path):
    plan = build_plan(_raw_root(tmp_path), tmp_path / "out", step_rate=2.0)
    assert len([r for r in plan.rows if r.table == "ablation"]) == 9 and len(plan.rows) == 10
    assert len(plan.trainings) == 7
    shared = {t.name: [r.label for r in t.rows] for t in plan.trainings if len(t.rows) > 1}
    assert shared == {"polyline": ["Polyline", "PSPNet", "(4,4,128,10)"],
                      "backbone-pspnet+resnet50": ["PSPNet + ResNet-50", "ALGT (PSPNet + ResNet-50)"]}
    backbone = {r.label: plan.evaluation_of(r).training.config["model"]["backbone"] for r in plan.rows}
    assert backbone == {"Polyline": "pspnet", "Bezier": "pspnet", "ResNet-50": "resnet50", "ViT": "vit_b_16",
                        "PSPNet": "pspnet", "PSPNet + ResNet-50": "pspnet+resnet50", "(1,1,64,10)": "pspnet",
                        "(2,2,128,20)": "pspnet", "(4,4,128,10)": "pspnet",
                        "ALGT (PSPNet + ResNet-50)": "pspnet+resnet50"}
    steps = {t.name: t.total_steps for t in plan.trainings}
    assert steps["polyline"] == 90000 and steps["backbone-resnet50"] == steps["backbone-vit_b_16"] == 60000
    assert plan.trainings[0].seconds_left() == 90000 / 2.0
    assert {r.split for r in ABLATION_ROWS} == {"eval"} and TEST_ROWS[0].split == "test"
    test_eval = plan.evaluation_of(TEST_ROWS[0])
    assert test_eval.checkpoint == "checkpoint-best.pt" and "withholds the test tiles" in test_eval.skip_reason
    assert plan.evaluation_of(ABLATION_ROWS[0]).checkpoint == "checkpoint-last.pt"
    assert all(t.needed for t in plan.trainings)  # the test row's training is an ablation row's
    alone = build_plan(_raw_root(tmp_path / "a"), tmp_path / "out3", rows=TEST_ROWS)
    assert not alone.trainings[0].needed  # no test tiles: nothing to train for it
    with_test = build_plan(_raw_root(tmp_path / "t", ("train", "eval", "test")), tmp_path / "out2")
    assert with_test.evaluation_of(TEST_ROWS[0]).skip_reason is None


def test_dry_run_prints_the_plan_and_bad_input_exits_2(tmp_path, capsys):
    root = _raw_root(tmp_path)
    assert main(["paper-tables", "--data", str(root), "--out", str(tmp_path / "o"), "--dry-run",
                 "--step-rate", "5"]) == 0
    out = capsys.readouterr().out
    assert "9 ablation rows + 1 test-set row(s) = 7 distinct trainings, 570000 steps" in out
    assert "31.7 h" in out and "= polyline" in out and not (tmp_path / "o").exists()
    assert main(["paper-tables", "--data", str(tmp_path / "nope"), "--dry-run"]) == 2
    assert "no such directory" in capsys.readouterr().err


def _tiny_configs(tmp_path):
    """Stand-ins for configs/paper/ that train in seconds: the pipeline is what is tested here
    (tests/test_paper_faithful.py trains the paper's own model path)."""
    d = tmp_path / "configs"
    d.mkdir()
    (d / "default.yaml").write_text(
        "model: {backbone: efficientnet_lite0, pretrained: false, input_size: 32, hidden_dim: 16, enc_layers: 1,\n"
        "        dec_layers: 1, nheads: 2, dim_feedforward: 16, num_queries: 3, points: 6, anchors: border}\n"
        "loss: {mask_weight: 0.0}\n"
        "postprocess: {p_min: 0.0}\n"  # every path kept (straight to its anchor at first): graphs to score
        "data: {batch_size: 2, augment: {enabled: false}}\n"
        "train: {threads: 1, val_every: 0, ckpt_every: 2, warmup_steps: 1}\n"
        "stages: [{name: paths, steps: 4}]\n")
    for name in ("polyline.yaml", "backbone-pspnet.yaml"):  # the ablation base: one training, another model
        (d / name).write_text("base: default.yaml\nmodel: {hidden_dim: 24}\n")
    return d


def test_a_tiny_run_writes_both_tables_and_resumes_row_by_row(tmp_path, monkeypatch):
    city = make_city(tmp_path / "raw", city="paloalto", split="train")
    tiles = city["root"] / "paloalto" / "tiles"
    for split in ("eval", "test"):
        shutil.copytree(tiles / "train", tiles / split)
    rows = [ABLATION_ROWS[0], ABLATION_ROWS[4], TEST_ROWS[0]]  # Polyline, PSPNet (one training), test row
    out = tmp_path / "out"
    configs = _tiny_configs(tmp_path)

    def plan():
        return build_plan(city["root"], out, configs_dir=configs, steps_scale=0.5, rows=rows)

    first = plan()
    assert [t.name for t in first.trainings] == ["polyline", "default"]
    assert [int(s["steps"]) for s in first.trainings[0].config["stages"]] == [2]
    # a first run killed mid-way: resumed from its checkpoint-last.pt
    from algt.training import fit

    for split in ("train", "eval"):
        paper.prepare_split(first, split, 1, 6, None)
    longer = build_plan(city["root"], out, configs_dir=configs, rows=rows)  # 4 steps, checkpoint at 2
    fit(longer.trainings[0].config, longer.trainings[0].run_dir, stop_after=3, progress=False)
    assert longer.trainings[0].step == 0 and build_plan(city["root"], out, configs_dir=configs,
                                                        rows=rows).trainings[0].step == 2
    with pytest.raises(ValueError, match="trained with another config"):
        plan()  # steps x 0.5 is another schedule: that run is not silently continued
    resumed = build_plan(city["root"], out, configs_dir=configs, rows=rows)
    run_plan(resumed, max_samples=6, progress=False)

    ablation = json.loads((out / "ablation.json").read_text())["rows"]
    assert [r["status"] for r in ablation] == ["done", "done"]
    assert ablation[0]["algt"] == ablation[1]["algt"] and ablation[0]["step"] == 4
    assert ablation[0]["published"]["apls"] == 0.664
    test = json.loads((out / "test.json").read_text())["rows"]
    assert test[0]["status"] == "done" and test[0]["checkpoint"] == "checkpoint-best.pt"
    assert test[0]["published"]["apls"] == 0.714
    # the table's figures are the official metrics of the saved predictions on the test split
    scores = tmp_path / "test-scores.json"
    assert main(["evaluate", str(out / "runs" / "default" / "submission-test.pickle"),
                 str(resumed.split_dirs["test"] / "annotations.pickle"), "--split", "test", "--json", str(scores),
                 "--no-progress"]) == 0
    overall = {k: math.nan if v is None else v for k, v in json.loads(scores.read_text())["overall"].items()}
    assert overall["geo_recall"] > 0 and overall["iou"] > 0  # figures that can differ
    assert {k: test[0]["algt"][k] for k in overall} == pytest.approx(overall, abs=1e-9, nan_ok=True)
    md = (out / "ablation.md").read_text()
    assert "| Representation | Polyline | algt (polyline, step 4) |" in md and "| | | published | 0.479 |" in md
    assert (out / "runs" / "default" / "submission-test.pickle").is_file()

    # rerun: nothing is trained again; a removed evaluation is redone, alone
    (out / "runs" / "polyline" / "eval-eval.json").unlink()
    monkeypatch.setattr("algt.training.fit", lambda *a, **k: pytest.fail("a finished training was rerun"))
    again = run_plan(build_plan(city["root"], out, configs_dir=configs, rows=rows), progress=False)
    assert all(e.done for e in again.evaluations.values())


def test_measured_step_rates_give_the_time_estimate(tmp_path):
    plan = build_plan(_raw_root(tmp_path), tmp_path / "out", configs_dir=_tiny_configs(tmp_path),
                      rows=[ABLATION_ROWS[0]])
    training = plan.trainings[0]
    assert training.seconds_left() is None
    training.rates = paper.measure_step_rates(training, steps=1, device="cpu")
    assert list(training.rates) == ["paths"] and training.rates["paths"] > 0
    assert training.seconds_left() == pytest.approx(4 / training.rates["paths"])
    rows, lines = paper.format_plan(plan)
    assert rows[0][7] != "?" and "estimated training time left: ?" not in lines[2]


def test_a_run_without_train_and_eval_tiles_is_refused(tmp_path, capsys):
    root = tmp_path / "raw"
    (root / "paloalto").mkdir(parents=True)
    assert main(["paper-tables", "--data", str(root), "--out", str(tmp_path / "o")]) == 2
    assert "paloalto/tiles/train" in capsys.readouterr().err
