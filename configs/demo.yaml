# The demo (algt demo): ~18 minutes on a 2-core CPU, data included, on the synthetic dataset.
# Every key and its meaning: algt train --print-config configs/demo.yaml. How each value was
# chosen (dated experiments): docs/learning.md.
#   algt demo                                     (generates data/, trains, predicts, reports)
#   algt train --config configs/demo.yaml data.train_dir=DIR data.val_dir=DIR --out runs/x
model:
  backbone: efficientnet_lite0   # ImageNet weights from its PyPI wheel (no download)
  output_stride: 16
  pretrained: true
  frozen_stages: 3        # stem + stages 1-3 frozen
  input_crop: 256         # the ROI alone (256 context px), resized to input_size
  input_size: 128
  representation: polyline
  points: 20
  hidden_dim: 128
  enc_layers: 3
  dec_layers: 3
  num_queries: 20
  anchors: border         # end-point anchor queries (algt.models.anchors)
  nheads: 8
  dim_feedforward: 256
  dropout: 0.0
  aux_loss: true
  mask_head: true         # lane masks predicted from the encoder output
  exist_features: mask    # existence also reads the predicted ego-lane mask under the query's path
  refine_points: true     # points moved by offsets read from the stride-4/8 maps (algt.models.refine)
loss: {alpha: 50.0, beta: 1.0, mask_weight: 1.0, match_alpha: 2.0, match_anchor: 3.0}
postprocess: {p_min: 0.35, p_rel: 0.7, d_max: 8.0, curve_samples: 20, aggregation: divergence}
data:
  batch_size: 8
  num_workers: 0
  cache: true             # items in the model's view kept in memory (~1 GB)
train:
  lr: 5.0e-4
  backbone_lr: 2.0e-4
  warmup_steps: 50
  grad_clip: 1.0
  amp: none
  threads: 2
  channels_last: true
  log_every: 20
  val_every: 1000
  ckpt_every: 1000
  best_metric: apls
stages:
  - {name: paths, steps: 3800, losses: {}, freeze_regressor: false}
