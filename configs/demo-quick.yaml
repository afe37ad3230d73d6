# algt demo --quick: the demo configuration for a ~3 minute first look (weaker by design): the same
# model (anchor queries, mask head, existence from the mask, point refinement) for 480 steps at twice
# the learning rate (tune-split APLS at 480 steps: lr 5e-4 0.368 with learned queries; lr 1e-3 0.456
# learned queries, 0.479 anchors, 1.5e-3 0.492 anchors; lr 2e-3 0.399 learned queries; 600 steps of batch 6
# at 1e-3: 0.503 but 3.2 min for the whole quick demo; README "Results of the demo", measured 2026-12-16)
base: demo.yaml
# p_min 0.2, d_max 10, nearest: the best APLS of p_min 0.15-0.3 x d_max 8/10 x nearest/divergence on the
# tune split (seed 100; 0.479) for a 480-step run on 400 samples
postprocess: {p_min: 0.2, d_max: 10.0, aggregation: nearest}
train:
  lr: 1.0e-3
  backbone_lr: 4.0e-4
  val_every: 0
  ckpt_every: 0
  log_every: 10
stages:
  - {name: paths, steps: 480, losses: {}, freeze_regressor: false}
