# Ablation: (n_enc, n_dec, c, n_Q) = (1, 1, 64, 10).
base: default.yaml
model: {enc_layers: 1, dec_layers: 1, hidden_dim: 64, num_queries: 10, dim_feedforward: 512}
