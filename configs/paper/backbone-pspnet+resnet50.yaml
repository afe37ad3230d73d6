# Ablation: pspnet+resnet50 backbone = the paper default (this file names the table row).
base: default.yaml
