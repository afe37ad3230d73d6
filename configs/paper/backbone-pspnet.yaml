# Ablation: the PSPNet ego-lane regressor's features F1 alone (no ResNet-50 branch).
base: default.yaml
model: {backbone: pspnet}
