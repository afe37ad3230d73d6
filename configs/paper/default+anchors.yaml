# The test-set model (default.yaml) with algt's end-point anchor queries (algt.models.anchors), the
# change that made the existence head learn at demo scale (docs/learning.md): each of 20 queries
# refines a reference path from the ego to a point on the ROI border, and the matching adds the
# distance from a GT path's end to the query's anchor (match_anchor 3), so a query keeps its GT
# path from step to step. Not the method: default.yaml stays the paper's configuration.
base: default.yaml
model:
  anchors: border
  num_queries: 20
loss: {match_anchor: 3.0}
