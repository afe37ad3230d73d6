"""The synthetic aerial successor-LGP dataset: algt's embedded default.

``generate_samples`` / ``write_split`` / ``SyntheticStream`` draw samples from procedurally built
and rendered worlds (:mod:`.world`, :mod:`.render`, :mod:`.styles`); :mod:`.stats` compares their
graphs with the real annotations.
"""

from algt.data.synthetic.generator import SAMPLES_PER_WORLD, generate_samples, world_samples, write_split
from algt.data.synthetic.styles import STYLE_PRESETS, STYLES

__all__ = ["STYLES", "STYLE_PRESETS", "SAMPLES_PER_WORLD", "SyntheticStream", "generate_samples",
           "world_samples", "write_split"]


def __getattr__(name: str):
    if name == "SyntheticStream":  # imports torch: only when asked for
        from algt.data.synthetic.stream import SyntheticStream

        return SyntheticStream
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
