# Ablation: resnet50 backbone alone (no PSPNet ego-lane regressor, hence a single path stage).
base: default.yaml
model: {backbone: resnet50}
stages:
  - {name: paths, steps: 60000, losses: {mask_weight: 0.0}, freeze_regressor: false}
