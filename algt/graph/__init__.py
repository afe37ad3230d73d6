"""Lane-graph core: maximal paths, curve representations, aggregation and file I/O.

Convention (the benchmark's): ``networkx.DiGraph`` whose nodes carry ``pos`` = float64 ``[x, y]``
in pixels of the 256x256 ROI (x = column, y = row pointing down); the ego starts near (128, 255)
facing up (towards y = 0).
"""

import math

ROI_SIZE = 256
CONTEXT_SIZE = 512
ROI_OFFSET = (CONTEXT_SIZE - ROI_SIZE) // 2  # 128: the ROI is context[128:384, 128:384]
EGO_ROI_XY = (128.0, 255.0)
METRES_PER_PIXEL = 0.15

# The registries of choices (here, import-light, so that the command line and the config checks
# can name them without importing numpy/scipy): path representations (algt.graph.curves) and
# aggregation rules (algt.graph.aggregate).
REPRESENTATIONS = ("polyline", "bezier")
AGGREGATION_RULES = ("nearest", "divergence")


def wrap_angle(angle):
    """An angle in radians (a float or a numpy array) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2 * math.pi) - math.pi
