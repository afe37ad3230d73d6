"""algt: the Aerial Lane Graph Transformer for successor lane-graph prediction."""

__version__ = "0.1.0"
