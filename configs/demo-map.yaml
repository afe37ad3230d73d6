# The model for whole-area maps (algt map): configs/demo.yaml trained twice as long (7600 steps,
# ~40 minutes on a 2-core CPU instead of ~18). What it gains on the map and on single crops:
# docs/mapping.md ("Training length and the map").
#   algt demo --config configs/demo-map.yaml --out runs/demo-map
#   algt map IMAGE --checkpoint runs/demo-map/train/checkpoint-last.pt --out runs/map
base: demo.yaml
stages:
  - {name: paths, steps: 7600, losses: {}, freeze_regressor: false}
