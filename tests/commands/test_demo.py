import json

from algt.cli import main
from algt.graph.io import load_benchmark_pickle

TINY = ["model.input_size=64", "model.hidden_dim=32", "model.dim_feedforward=64", "model.nheads=4",
        "model.enc_layers=1", "model.dec_layers=1", "stages.0.steps=4", "data.batch_size=4",
        "train.threads=1"]


def test_quick_demo_pipeline_writes_the_whole_report(tmp_path, capsys):
    out = tmp_path / "demo"
    args = ["demo", "--quick", "--out", str(out), "--workers", "1", "--train-samples", "12", "--eval-samples", "6"]
    assert main(args + TINY) == 0
    for name in ("report.md", "metrics.json", "learning_curve.png", "qualitative.png", "submission.pickle",
                 "train/config.yaml", "train/checkpoint-last.pt", "train/metrics.jsonl"):
        assert (out / name).is_file(), name
    assert len(list((out / "failures").glob("*.png"))) == 4
    metrics = json.loads((out / "metrics.json").read_text())
    assert set(metrics) == {"model", "oracle_polyline20"}
    assert 0.9 < metrics["oracle_polyline20"]["overall"]["geo_recall"] <= 1.0
    submission = load_benchmark_pickle(out / "submission.pickle")
    annotations = load_benchmark_pickle(out / "data" / "eval" / "annotations.pickle")
    assert {c: set(s["eval"]) for c, s in submission.items()} == {c: set(s["eval"]) for c, s in annotations.items()}
    report = (out / "report.md").read_text()
    assert "oracle polyline-20" in report and "GEO Precision" in report
    assert "demo done" in capsys.readouterr().out
    # a second run reuses the generated data (the sample files are not rewritten) and, on the same
    # data and seed, trains and scores the same
    def files(split):
        return {p.name: (p.stat().st_ino, p.stat().st_mtime_ns) for p in (out / "data" / split).iterdir()
                if p.name != "annotations.pickle"}

    before = {split: files(split) for split in ("train", "eval")}
    assert len(before["train"]) >= 12 and len(before["eval"]) >= 6
    assert main(args + TINY) == 0
    assert {split: files(split) for split in ("train", "eval")} == before
    assert json.loads((out / "metrics.json").read_text()) == metrics
    steps = [json.loads(line)["step"] for line in (out / "train" / "metrics.jsonl").read_text().splitlines()
             if json.loads(line)["kind"] == "train"]
    assert steps == sorted(set(steps))  # a fresh training log, not the first run's appended to


def test_demo_renders_its_train_split_with_the_configs_levers_and_negatives(tmp_path):
    out = tmp_path / "demo"
    args = ["demo", "--quick", "--out", str(out), "--workers", "1", "--train-samples", "2", "--eval-samples", "2",
            "data.levers=[camera]", "data.lever_share=0.5", "data.negative_share=0.25"]
    assert main(args + TINY + ["stages.0.steps=1"]) == 0
    rendering = {split: json.loads((out / "data" / split / "synth.json").read_text()) for split in ("train", "eval")}
    assert rendering["train"]["levers"] == ["camera"] and rendering["train"]["lever_share"] == 0.5
    assert rendering["train"]["negative_share"] == 0.25
    assert rendering["eval"]["levers"] == [] and rendering["eval"]["negative_share"] == 0  # the eval split stays plain
