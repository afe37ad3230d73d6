# The demo (algt demo): about 18 minutes on a 2-core CPU (data included) on the synthetic dataset.
# A small pretrained CPU backbone (EfficientNet-Lite0: ImageNet weights from its PyPI wheel, no
# download; stem + first 3 stages frozen) at output stride 16 on a 128 px view of the ROI (8x8
# tokens), a (n_enc, n_dec, c, n_Q) = (3, 3, 128, 20) path predictor with DETR's auxiliary losses
# and end-point anchor queries (algt.models.anchors: each query refines a reference path from the
# ego to a point on the ROI border, and the matching follows the anchors, so the existence head gets
# a stable target; README "Learning"), a mask head (the lane masks predicted densely from the
# encoder output, the cheap stand-in for the method's ego-lane regressor: the stacked PSPNet
# regressor costs ~3x per step on a CPU), point refinement (each polyline point moved by an offset read
# from the backbone's stride-4/8 maps around it, algt.models.refine), polyline-20, one path stage. Items (image + both lane
# masks) are made in the model's view and cached in memory, and the weights are channels-last:
# ~3.9 steps/s of batch 8 on 2 cores over the run (measured 2026-12-16).
#   algt demo                                     (generates data/, trains, predicts, reports)
#   algt train --config configs/demo.yaml data.train_dir=DIR data.val_dir=DIR --out runs/x
model:
  backbone: efficientnet_lite0
  output_stride: 16
  pretrained: true
  frozen_stages: 3        # stem + stages 1-3 frozen: no backward pass at high resolution
  input_crop: 256         # the ROI alone, at 2 context px per model px (the whole 512 context: 4 px)
  input_size: 128
  representation: polyline
  points: 20
  hidden_dim: 128
  enc_layers: 3           # 3/3 instead of 2/2: tune APLS 0.570 -> 0.597, SDA@50 0.41 -> 0.45 at 1000 steps (README "Learning")
  dec_layers: 3
  num_queries: 20
  anchors: border         # end-point anchors: the existence BCE ends at 0.39x its constant prior (was 0.68x)
  nheads: 8
  dim_feedforward: 256
  dropout: 0.0
  aux_loss: true
  mask_head: true         # dense lane masks from the encoder output (README "Learning": APLS 0.46 -> 0.56 at 1000 steps)
  exist_features: mask    # existence also reads the predicted ego-lane mask under the query's path
  refine_points: true     # each point moved by an offset read from the backbone's stride-4/8 maps (README "Learning")
# alpha 50: the control points are in [0, 1] of the ROI, so their MSE is small next to the BCE
# match_alpha 2: the summed L1 cost then weighs about as much as the existence term (alpha 50 would
# make the matching purely geometric, and near-duplicate queries would swap the GT between steps)
# match_anchor 3: plus the distance from a GT path's end to each query's anchor
# mask_weight 1: the BCE of each lane mask of the mask head (context lanes, ego lanes), at 32x32
loss: {alpha: 50.0, beta: 1.0, mask_weight: 1.0, match_alpha: 2.0, match_anchor: 3.0}
# p_min 0.35, p_rel 0.7, d_max 8, aggregation divergence (splits placed where the paths part,
# algt.graph.aggregate; p_rel: a path scoring >= 0.7 x the image's best is kept too, so an unsure
# image keeps its best paths instead of an empty graph), chosen on two tuning splits (seeds 100 and
# 101, 200 samples each) that play no part in the reported figures: of p_min 0.35-0.55 x p_rel
# 1 / 0.7 / 0.6 / 0.5 (bench/diagnose_existence.py --p-rel, README "Learning"), the setting whose
# smallest margin over the demo targets, on the mean of both splits, is largest, for this 3800-step
# checkpoint (GEO 0.671/0.675, APLS 0.737, SDA@50 0.516 there; the 3000-step run's choice, p_min 0.4 /
# p_rel 0.7, gives 0.677/0.667, 0.730, 0.513 with it)
postprocess: {p_min: 0.35, p_rel: 0.7, d_max: 8.0, curve_samples: 20, aggregation: divergence}
data:
  batch_size: 8
  num_workers: 0
  cache: true             # items in the 128 px view kept in memory (~1 GB with the masks): no PNG decoding after epoch 1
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
# 3800 steps (was 3000): on the two tuning splits APLS 0.688 -> 0.730, SDA@50 0.484 -> 0.513 at p_min 0.4 /
# p_rel 0.7 (README "Learning"), for 3.2 more minutes of the 20-minute budget
stages:
  - {name: paths, steps: 3800, losses: {}, freeze_regressor: false}
