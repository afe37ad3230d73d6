# Ablation row: polyline of 20 points = the paper default (this file names the table row).
base: default.yaml
