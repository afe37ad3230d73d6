"""algt: the Aerial Lane Graph Transformer for successor lane-graph prediction.

``algt.Predictor`` (:mod:`algt.predictor`) is the Python entry point; it is imported on first
use, so ``import algt`` stays light (no torch).
"""

__version__ = "0.1.0"
__all__ = ["Predictor", "__version__"]


def __getattr__(name: str):
    if name == "Predictor":
        from algt.predictor import Predictor

        return Predictor
    raise AttributeError(f"module 'algt' has no attribute {name!r}")
