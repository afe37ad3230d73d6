# algt demo --quick: the demo's model for a ~3 minute first look (weaker by design): a 96 px view,
# 640 steps at twice the demo's learning rate. How it was chosen: docs/learning.md.
base: demo.yaml
model:
  input_size: 96
  enc_layers: 2
  dec_layers: 2
postprocess: {p_min: 0.25, p_rel: 0.6, d_max: 10.0, aggregation: nearest}
train:
  lr: 1.0e-3
  backbone_lr: 4.0e-4
  val_every: 0
  ckpt_every: 0
  log_every: 10
stages:
  - {name: paths, steps: 640, losses: {}, freeze_regressor: false}
