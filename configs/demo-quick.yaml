# algt demo --quick: the demo configuration for a ~4 minute first look (weaker by design).
base: demo.yaml
# learned queries, as the method: the anchor queries of demo.yaml pay off only after ~2000 steps
# (600 steps with anchors: APLS 0.218 on the quick eval split, measured 2026-12-16)
# existence from the query alone: at 600 steps the ego mask is not yet a signal (exist_features: mask
# gave APLS 0.240 vs 0.415 on the tune split, measured 2026-12-16)
model: {anchors: none, num_queries: 10, exist_features: query}
loss: {match_anchor: 0.0}
train:
  val_every: 0
  ckpt_every: 0
  log_every: 10
stages:
  - {name: paths, steps: 600, losses: {}, freeze_regressor: false}
