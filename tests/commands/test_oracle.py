import subprocess
import sys

from algt.cli import main
from algt.graph.io import load_benchmark_pickle


def test_help_lists_the_commands(capsys):
    assert main([]) == 0
    out = capsys.readouterr().out
    assert "oracle" in out and "usage: algt" in out
    proc = subprocess.run([sys.executable, "-m", "algt", "oracle", "--help"], capture_output=True, text=True)
    assert proc.returncode == 0 and "examples:" in proc.stdout


def test_oracle_on_the_real_annotations(shared, tmp_path, capsys):
    gt_path = shared / "urbanlanegraph" / "annotations_successor_lgp_eval.pickle"
    out = tmp_path / "oracle.pickle"
    assert main(["oracle", str(gt_path), "--representation", "bezier", "--points", "10", "--out", str(out)]) == 0
    summary = capsys.readouterr().out
    assert "wrote 561 samples" in summary and "split count preserved" in summary
    gt, pred = load_benchmark_pickle(gt_path), load_benchmark_pickle(out)
    assert {c: set(s["eval"]) for c, s in pred.items()} == {c: set(s["eval"]) for c, s in gt.items()}


def test_oracle_reports_a_bad_file(tmp_path, capsys):
    bad = tmp_path / "bad.pickle"
    bad.write_bytes(b"not a pickle")
    assert main(["oracle", str(bad), "--out", str(tmp_path / "o.pickle")]) == 2
    assert "bad.pickle" in capsys.readouterr().err
