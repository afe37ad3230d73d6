# Ablation: Bezier curves of degree 10 (11 control points) instead of 20-point polylines.
base: default.yaml
model: {representation: bezier, points: 10}
