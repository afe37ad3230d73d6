# Ablation: (n_enc, n_dec, c, n_Q) = (4, 4, 128, 10) = the paper default (this file names the table row).
base: default.yaml
