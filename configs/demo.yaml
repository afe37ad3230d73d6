# Demo: trains something sensible in ~10-15 min on a 2-core CPU, from the synthetic stream.
# A small pretrained CPU backbone (EfficientNet-Lite0, ImageNet weights from its PyPI wheel, no
# download), 128 px input, a (2, 2, 64, 10) path predictor, one path stage (no PSPNet regressor:
# it would cost most of the CPU budget). Validation on 24 synthetic eval samples.
#   algt train --config configs/demo.yaml --out runs/demo
model:
  backbone: efficientnet_lite0
  pretrained: true
  input_size: 128
  representation: polyline
  points: 20
  hidden_dim: 64
  enc_layers: 2
  dec_layers: 2
  num_queries: 10
  nheads: 4
  dim_feedforward: 256
  dropout: 0.1
loss: {alpha: 5.0, beta: 1.0, mask_weight: 0.0}
data:
  stream: true
  val_samples: 24
  batch_size: 8
  num_workers: 0
train:
  lr: 5.0e-4
  backbone_lr: 1.0e-4
  warmup_steps: 50
  grad_clip: 0.1
  amp: none
  threads: 2
  log_every: 10
  val_every: 100
  ckpt_every: 100
  best_metric: apls
stages:
  - {name: paths, steps: 300, losses: {}, freeze_regressor: false}
