# The ablation row "ResNet-50" (backbone-resnet50.yaml) with algt's mask head, the change that made
# the demo learn fastest (docs/learning.md): without the PSPNet ego-lane regressor nothing
# supervises the features densely, so a light head predicts the context- and ego-lane masks (the
# regressor's targets) from the encoder output, and the existence head also reads the predicted
# ego-lane probability under each query's path. Not the method: backbone-resnet50.yaml stays the
# paper's row.
base: backbone-resnet50.yaml
model:
  mask_head: true
  exist_features: mask
stages:
  - {name: paths, steps: 60000, losses: {mask_weight: 1.0}, freeze_regressor: false}
