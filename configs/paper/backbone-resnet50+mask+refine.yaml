# backbone-resnet50+mask.yaml plus algt's point refinement (docs/learning.md): the last decoder
# layer's polyline points each moved by an offset read from the ResNet's layer1/layer2 maps (strides
# 4 and 8) around the point; the decoder places points only through attention over the coarse
# stride-32 grid. Not the method: backbone-resnet50.yaml stays the paper's row.
base: backbone-resnet50+mask.yaml
model:
  refine_points: true
