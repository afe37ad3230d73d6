# algt demo --quick: the demo configuration for a ~3 minute first look (weaker by design): the same
# model (anchor queries, mask head, existence from the mask, point refinement) on a 96 px view of the
# ROI (6x6 tokens; 1.35x the steps per second of the demo's 128 px on 2 cores) for 640 steps at twice
# the demo's learning rate. Tune-split APLS (seed 100, each run's best postprocess; README "Results
# of the demo", measured 2026-12-16): 128 px x 480 steps: lr 5e-4 0.368, 1e-3 0.456 (learned
# queries), 1e-3 0.479 / 1.5e-3 0.492 (anchors); 96 px at 1e-3: 640 steps 0.513 (0.535 with p_rel),
# 720 steps 0.519 (but over the 3 minutes); 128 px with stages 4-6 frozen too, 750 steps: 0.398.
base: demo.yaml
model:
  input_size: 96
  enc_layers: 2           # the quick demo keeps the 2/2 transformer it was measured with
  dec_layers: 2
# p_min 0.25, p_rel 0.6, d_max 10, nearest: the best APLS of p_min 0.15-0.35 x p_rel 0 / 0.6 / 1 x d_max
# 8/10 x nearest/divergence on the tune split (0.535) for a 640-step run on 400 samples
postprocess: {p_min: 0.25, p_rel: 0.6, d_max: 10.0, aggregation: nearest}
train:
  lr: 1.0e-3
  backbone_lr: 4.0e-4
  val_every: 0
  ckpt_every: 0
  log_every: 10
stages:
  - {name: paths, steps: 640, losses: {}, freeze_regressor: false}
