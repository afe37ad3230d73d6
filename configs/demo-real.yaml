# The demo for real aerial imagery: configs/demo.yaml trained on synthetic images half of which
# carry the renderer's realism levers (mature tree crowns over the lanes; the real crops' camera:
# colour cast, haze, blur, JPEG). Same model, steps and time as the demo; what it gains on the real
# UrbanLaneGraph crops and costs on the synthetic held-out split: docs/real-imagery.md.
#   algt demo --config configs/demo-real.yaml --out runs/demo-real
base: demo.yaml
data:
  levers: [canopy, camera]
  lever_share: 0.5
