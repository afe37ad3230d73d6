# The model for whole-area maps (algt map): configs/demo.yaml trained eight times as long (30400
# steps, about two hours on a 2-core CPU instead of ~18 minutes). What it gains on the map and on
# single crops: docs/mapping.md ("Training length and the map").
#   algt demo --config configs/demo-map.yaml --out runs/demo-map
#   algt map IMAGE --checkpoint runs/demo-map/train/checkpoint-last.pt --out runs/map
base: demo.yaml
stages:
  - {name: paths, steps: 30400, losses: {}, freeze_regressor: false}
