"""Bad input to every command: exit code 2, one line naming the input, nothing partial left.

Each row is (command line, text the one-line message must contain, outputs that must not exist,
fault). ``{t}`` in an argument is the test's directory and ``{ckpt}``/``{crop}``/... name the
shared inputs below. Faults are injected into the one atomic writer (algt.fileio): ``enospc``
lets half of the first write land and then fails with "No space left on device", ``eacces``
refuses to create the file (the suite runs as root, which ignores permission bits).
"""

import errno
import os
import pickle
import shlex

import cv2
import numpy as np
import pytest
import torch

from algt import fileio, models
from algt.checkpoint import save_checkpoint
from algt.config import load_config
from helpers_engine import TINY_MODEL, line_graph, make_sample, write_samples
from helpers_faults import DiskFullFile, run_cli




class _Evil:
    def __reduce__(self):
        return (os.system, ("touch /tmp/algt-pwned",))


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    d = tmp_path_factory.mktemp("inputs")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = load_config(None, TINY_MODEL + ["postprocess.p_min=0.0"])
    save_checkpoint(d / "ckpt.pt", model=models.build_model(dict(cfg["model"])), optimizer=None, scheduler=None,
                    step=0, config=cfg)
    raw = bytearray((d / "ckpt.pt").read_bytes())
    raw[len(raw) // 2:len(raw) // 2 + 256] = bytes(256)  # zeroes inside the weights
    (d / "damaged.pt").write_bytes(bytes(raw))
    (d / "junk.pt").write_bytes(b"not a checkpoint at all")
    cv2.imwrite(str(d / "crop.png"), cv2.cvtColor(make_sample("x_0", 1).rgb_context, cv2.COLOR_RGB2BGR))
    cv2.imwrite(str(d / "small.png"), np.zeros((300, 200, 3), np.uint8))
    write_samples(d / "samples", 2)
    (d / "nosamples").mkdir()
    gt = {"austin": {"eval": {"a": line_graph(), "b": line_graph(100.0)}}}
    (d / "gt.pickle").write_bytes(pickle.dumps(gt))
    (d / "pred.pickle").write_bytes(pickle.dumps(gt))
    (d / "pred-int.pickle").write_bytes(pickle.dumps({"austin": {"eval": {0: line_graph(), 1: line_graph()}}}))
    (d / "evil.pickle").write_bytes(pickle.dumps({"austin": {"eval": {"a": _Evil()}}}))
    (d / "junk.pickle").write_bytes(b"this is not a pickle")
    (d / "bad.yaml").write_text("train: {lr: [unclosed\n")
    (d / "typo.yaml").write_text("train: {lr: fast}\n")
    (d / "afile").write_text("a file, not a directory\n")
    return d


# id: (argv, message fragment, outputs that must not exist, fault)
CASES = {
    # --- oracle
    "oracle-missing-gt": ("oracle {t}/nope.pickle --representation polyline --out {t}/o.pickle",
                          "{t}/nope.pickle: cannot read file (No such file or directory)", ["o.pickle"], None),
    "oracle-junk-gt": ("oracle {junk.pickle} --representation polyline --out {t}/o.pickle",
                       "junk.pickle: not a readable pickle", ["o.pickle"], None),
    "oracle-out-is-dir": ("oracle {gt.pickle} --representation polyline --out {t}",
                          "{t}: is a directory", [], None),
    "oracle-disk-full": ("oracle {gt.pickle} --representation polyline --out {t}/o.pickle",
                         "{t}/o.pickle: No space left on device", ["o.pickle"], "enospc"),
    "oracle-bad-representation": ("oracle {gt.pickle} --representation spline --out {t}/o.pickle",
                                  "argument --representation: invalid choice: 'spline'", ["o.pickle"], None),
    # --- evaluate
    "evaluate-missing-pred": ("evaluate {t}/nope.pickle {gt.pickle} --json {t}/s.json",
                              "{t}/nope.pickle: cannot read file (No such file or directory)", ["s.json"], None),
    "evaluate-junk-pred": ("evaluate {junk.pickle} {gt.pickle} --json {t}/s.json", "junk.pickle: not a readable pickle",
                           ["s.json"], None),
    "evaluate-malicious": ("evaluate {evil.pickle} {gt.pickle} --json {t}/s.json", "evil.pickle: refused to unpickle",
                           ["s.json"], None),
    "evaluate-missing-gt": ("evaluate {pred.pickle} {t}/gt.pickle --json {t}/s.json",
                            "{t}/gt.pickle: cannot read file", ["s.json"], None),
    "evaluate-gt-is-dir": ("evaluate {pred.pickle} {t}", "{t}: cannot read file (Is a directory)", [], None),
    "evaluate-workers-0": ("evaluate {pred.pickle} {gt.pickle} --workers 0", "--workers must be >= 1", [], None),
    "evaluate-json-is-dir": ("evaluate {pred.pickle} {gt.pickle} --json {t}", "{t}: is a directory", [], None),
    "evaluate-json-disk-full": ("evaluate {pred.pickle} {gt.pickle} --json {t}/s.json",
                                "{t}/s.json: No space left on device", ["s.json"], "enospc"),
    "evaluate-json-denied": ("evaluate {pred.pickle} {gt.pickle} --json {t}/s.json",
                             "{t}/s.json: cannot create file (Permission denied)", ["s.json"], "eacces"),
    "evaluate-unknown-split": ("evaluate {pred.pickle} {gt.pickle} --split test --json {t}/s.json",
                               "no split 'test'", ["s.json"], None),
    "evaluate-nothing-matches": ("evaluate {pred-int.pickle} {gt.pickle} --json {t}/s.json",
                                 "pred-int.pickle: none of the 2 annotated samples", ["s.json"], None),
    "evaluate-full-not-tiles": ("evaluate {pred.pickle} {gt.pickle} --task full --json {t}/s.json",
                                "tile id 'a' is not of the Full-LGP form city_i_X_Y", ["s.json"], None),
    # --- synth
    "synth-under-dev-null": ("synth /dev/null/x --samples 2", "/dev/null: is not a directory", [], None),
    "synth-out-is-file": ("synth {afile} --samples 2", "afile: is not a directory", [], None),
    "synth-samples-0": ("synth {t}/s --samples 0", "--samples must be >= 1, got 0", ["s"], None),
    "synth-workers-0": ("synth {t}/s --samples 2 --workers 0", "--workers must be >= 1, got 0", ["s"], None),
    "synth-bad-split": ("synth {t}/s --split test", "argument --split: invalid choice: 'test'", ["s"], None),
    "synth-unknown-lever": ("synth {t}/s --samples 2 --levers canopy,fog", "unknown realism lever(s) ['fog']", ["s"],
                            None),
    "synth-full-levers": ("synth --task full {t}/f --tiles 1 --levers camera", "--levers and --lever-share are for the "
                          "successor task", ["f"], None),
    "synth-lever-share-2": ("synth {t}/s --samples 2 --lever-share 2", "lever share must be in [0, 1], got 2.0", ["s"],
                            None),
    "synth-negative-share-1": ("synth {t}/s --samples 2 --negative-share 1", "--negative-share: negative share must "
                               "be in [0, 1), got 1.0", ["s"], None),
    "synth-negatives-in-eval": ("synth {t}/s --samples 2 --split eval --negative-share 0.2", "off-lane (negative) "
                                "samples are for the train split, not 'eval'", ["s"], None),
    "synth-full-negatives": ("synth --task full {t}/f --tiles 1 --negative-share 0.2", "--negative-share is for the "
                             "successor task's train split", ["f"], None),
    "synth-disk-full": ("synth {t}/s --samples 1", "No space left on device", ["s/*"], "enospc"),
    "synth-disk-full-in-a-worker": ("synth {t}/s --samples 1 --workers 2", "No space left on device", ["s/*"],
                                    "enospc"),
    "synth-full-tiles-0": ("synth --task full {t}/f --tiles 0", "--tiles must be >= 1, got 0", ["f"], None),
    "synth-full-no-out": ("synth --task full --tiles 1", "give an output directory for --task full", [], None),
    "synth-full-out-is-file": ("synth --task full {afile}/f --tiles 1 --size 512", "afile: is not a directory",
                               [], None),
    # --- prepare
    "prepare-missing-root": ("prepare {t}/nowhere {t}/out --city austin --split eval",
                             "{t}/nowhere/austin: no such city directory", ["out"], None),
    "prepare-workers-0": ("prepare {t} {t}/out --city austin --split eval --workers 0",
                          "--workers must be at least 1, got 0", ["out"], None),
    "prepare-max-samples-0": ("prepare {t} {t}/out --city austin --split eval --max-samples 0",
                              "--max-samples must be at least 1, got 0", ["out"], None),
    "prepare-no-split": ("prepare {t} {t}/out --city austin", "the following arguments are required: --split",
                         ["out"], None),
    # --- train
    "train-bad-type": ("train --out {t}/run train.lr=abc", "override 'train.lr=abc': train.lr must be a number",
                       ["run"], None),
    "train-bad-range": ("train --out {t}/run data.batch_size=0", "data.batch_size must be >= 1, got 0", ["run"], None),
    "train-negative-share": ("train --out {t}/run data.negative_share=1.5", "data.negative_share: negative share "
                             "must be in [0, 1), got 1.5", ["run"], None),
    "train-section-scalar": ("train --out {t}/run train=5", "train must be a mapping, got 5", ["run"], None),
    "train-missing-config": ("train --config {t}/none.yaml --out {t}/run", "{t}/none.yaml: config file not found",
                             ["run"], None),
    "train-broken-yaml": ("train --config {bad.yaml} --out {t}/run", "bad.yaml: not valid YAML", ["run"], None),
    "train-yaml-type": ("train --config {typo.yaml} --out {t}/run", "typo.yaml: train.lr must be a number",
                        ["run"], None),
    "train-missing-data": ("train --out {t}/run data.train_dir={t}/nowhere", "{t}/nowhere: not a sample directory",
                           ["run"], None),
    "train-empty-data": ("train --out {t}/run data.train_dir={nosamples}", "nosamples: no complete samples",
                         ["run"], None),
    "train-resume-missing": ("train --out {t}/run --resume {t}/none.pt data.train_dir={samples}",
                             "{t}/none.pt: checkpoint not found", ["run"], None),
    "train-resume-damaged": ("train --out {t}/run --resume {damaged.pt} data.train_dir={samples}",
                             "damaged.pt: damaged checkpoint", ["run"], None),
    "train-out-is-file": ("train --out {afile}/run data.train_dir={samples}", "afile: is not a directory", [], None),
    "train-unknown-best-metric": ("train --out {t}/run data.train_dir={samples} data.val_dir={samples} "
                                  "train.best_metric=apl stages.0.steps=1 data.batch_size=1 train.threads=1 "
                                  "model.backbone=resnet18 model.input_size=64 model.hidden_dim=8 model.nheads=2 "
                                  "model.dim_feedforward=8 model.enc_layers=0 model.dec_layers=1",
                                  "train.best_metric must be one of topo_precision", ["run"], None),
    "train-no-data": ("train --out {t}/run", "set data.train_dir (a sample directory) or data.stream=true", ["run"],
                      None),
    "train-flag-without-resume": ("train --out {t}/run --allow-config-change", "only applies with --resume",
                                  ["run"], None),
    # --- predict
    "predict-missing-ckpt": ("predict {t}/none.pt --image {crop.png}", "{t}/none.pt: checkpoint not found", [], None),
    "predict-junk-ckpt": ("predict {junk.pt} --image {crop.png} --out {t}/g.json",
                          "junk.pt: not a readable algt checkpoint", ["g.json"], None),
    "predict-damaged-ckpt": ("predict {damaged.pt} --image {crop.png} --out {t}/g.json",
                             "damaged.pt: damaged checkpoint", ["g.json"], None),
    "predict-missing-image": ("predict {ckpt.pt} --image {t}/none.png --out {t}/g.json", "{t}/none.png: image not found",
                              ["g.json"], None),
    "predict-out-is-dir": ("predict {ckpt.pt} --image {crop.png} --out {t}", "{t}: is a directory", [], None),
    "predict-disk-full": ("predict {ckpt.pt} --image {crop.png} --out {t}/g.json",
                          "{t}/g.json: No space left on device", ["g.json"], "enospc"),
    "predict-denied": ("predict {ckpt.pt} --image {crop.png} --out {t}/g.json",
                       "{t}/g.json: cannot create file (Permission denied)", ["g.json"], "eacces"),
    "predict-p-min-above-1": ("predict {ckpt.pt} {samples} --out {t}/sub.pickle --p-min 1.5",
                              "--p-min must be in [0, 1] (a score), got 1.5", ["sub.pickle"], None),
    "predict-d-max-0": ("predict {ckpt.pt} --image {crop.png} --out {t}/g.json --d-max 0",
                        "--d-max must be > 0 (pixels), got 0.0", ["g.json"], None),
    "predict-batch-0": ("predict {ckpt.pt} {samples} --out {t}/sub.pickle --batch-size 0",
                        "--batch-size must be >= 1, got 0", ["sub.pickle"], None),
    "predict-no-out": ("predict {ckpt.pt} {samples}", "--out submission.pickle is required", [], None),
    "predict-missing-samples": ("predict {ckpt.pt} {t}/none --out {t}/sub.pickle", "{t}/none: not a sample directory",
                                ["sub.pickle"], None),
    "predict-empty-samples": ("predict {ckpt.pt} {nosamples} --out {t}/sub.pickle", "nosamples: no complete samples",
                              ["sub.pickle"], None),
    "predict-submission-disk-full": ("predict {ckpt.pt} {samples} --out {t}/sub.pickle",
                                     "{t}/sub.pickle: No space left on device", ["sub.pickle"], "enospc"),
    "predict-both-modes": ("predict {ckpt.pt} {samples} --image {crop.png}",
                           "give one of: a sample directory, --image IMAGE, --images DIR|GLOB", [], None),
    # --- map
    "map-not-an-image": ("map {junk.pickle} --checkpoint {ckpt.pt} --out {t}/m",
                         "junk.pickle: not a readable image", ["m"], None),
    "map-missing-image": ("map {t}/none.png --checkpoint {ckpt.pt} --out {t}/m", "{t}/none.png: image not found",
                          ["m"], None),
    "map-missing-ckpt": ("map {crop.png} --checkpoint {t}/none.pt --out {t}/m", "{t}/none.pt: checkpoint not found",
                         ["m"], None),
    "map-junk-ckpt": ("map {crop.png} --checkpoint {junk.pt} --out {t}/m", "junk.pt: not a readable algt checkpoint",
                      ["m"], None),
    "map-both-drivers": ("map {crop.png} --checkpoint {ckpt.pt} --oracle --out {t}/m",
                         "give either --checkpoint CKPT or --oracle", ["m"], None),
    "map-oracle-without-gt": ("map {crop.png} --oracle --out {t}/m", "--oracle needs --gt", ["m"], None),
    "map-gt-without-tile": ("map {crop.png} --oracle --gt {gt.pickle} --out {t}/m",
                            "gt.pickle: no graph for tile 'map_0_0_0'", ["m"], None),
    "map-out-is-file": ("map {crop.png} --checkpoint {ckpt.pt} --out {afile}/m", "afile: is not a directory", [], None),
    "map-bad-gsd": ("map {crop.png} --checkpoint {ckpt.pt} --gsd 0 --out {t}/m",
                    "--gsd must be a positive number of metres per pixel, got 0.0", ["m"], None),
    # --- demo and ablate (fail before any data is generated)
    "demo-workers-0": ("demo --out {t}/demo --workers 0", "--workers must be >= 1, got 0", ["demo"], None),
    "demo-bad-override": ("demo --out {t}/demo --quick model.hidden_dim=abc",
                          "override 'model.hidden_dim=abc': model.hidden_dim must be an integer", ["demo"], None),
    "demo-missing-config": ("demo --out {t}/demo --config {t}/none.yaml", "{t}/none.yaml: config file not found",
                            ["demo"], None),
    "demo-out-is-file": ("demo --out {afile}/demo --quick", "afile: is not a directory", [], None),
    "ablate-workers-0": ("ablate --out {t}/abl --workers 0", "--workers must be >= 1, got 0", ["abl"], None),
    "ablate-train-samples-0": ("ablate --out {t}/abl --train-samples 0", "--train-samples must be >= 1, got 0",
                               ["abl"], None),
    "ablate-bad-override": ("ablate --out {t}/abl --quick postprocess.p_min=2",
                            "postprocess.p_min must be in [0, 1], got 2", ["abl"], None),
    # --- the command line itself
    "unknown-command": ("frobnicate", "invalid choice: 'frobnicate'", [], None),
}


class _OsProxy:
    """``os`` for algt.fileio only, with some functions replaced (the rest of the process keeps os)."""

    def __init__(self, **replaced):
        self.__dict__.update(replaced)

    def __getattr__(self, name):
        return getattr(os, name)




def _inject(monkeypatch, fault):
    if fault == "enospc":
        monkeypatch.setattr(fileio, "os", _OsProxy(fdopen=lambda fd, mode: DiskFullFile(os.fdopen(fd, mode))))
    elif fault == "eacces":
        def refuse(*args, **kwargs):
            raise PermissionError(errno.EACCES, "Permission denied")

        monkeypatch.setattr(fileio, "os", _OsProxy(open=refuse))


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input(case, inputs, tmp_path, monkeypatch, capfd):
    template, fragment, absent, fault = CASES[case]

    def fill(text):
        text = text.replace("{t}", str(tmp_path))
        for name in sorted(os.listdir(inputs), key=len, reverse=True):
            text = text.replace("{" + name + "}", str(inputs / name))
        return text

    argv = [fill(a) for a in shlex.split(template)]
    before = sorted(p.name for p in tmp_path.iterdir())
    _inject(monkeypatch, fault)
    capfd.readouterr()
    rc = run_cli(argv)
    err = capfd.readouterr().err.strip()  # the file descriptor: a C library's own line shows here too
    assert rc == 2, f"{case}: exit code {rc}, stderr: {err}"
    lines = err.splitlines()
    assert len(lines) == 1 and "Traceback" not in err, f"{case}: all of stderr is not one line:\n{err}"
    err = lines[0]
    command = argv[0] if argv[0] in ("oracle", "evaluate", "synth", "prepare", "train", "predict", "demo",
                                     "ablate", "map") else ""
    assert err.startswith(f"algt {command}: error: " if command else "algt: error: "), err
    assert fill(fragment) in err, f"{case}: {fill(fragment)!r} not in {err!r}"
    for pattern in absent:
        assert not list(tmp_path.glob(pattern)), f"{case}: {pattern} was left behind"
    assert not [p for p in tmp_path.rglob("*.tmp")], f"{case}: a temporary file was left behind"
    if not absent and not fault:
        assert sorted(p.name for p in tmp_path.iterdir()) == before, f"{case}: something was written"
    assert not os.path.exists("/tmp/algt-pwned")
