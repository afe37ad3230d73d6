"""The synthetic aerial successor-LGP dataset: algt's embedded default.

``generate_samples`` / ``write_split`` (and the training stream
:class:`algt.data.dataset.SyntheticStream`) draw samples from procedurally built and rendered worlds (:mod:`.world`, :mod:`.render`, :mod:`.styles`); :mod:`.stats` compares their
graphs with the real annotations.
"""

from algt.data.synthetic.generator import SAMPLES_PER_WORLD, generate_samples, world_samples, write_split
from algt.data.synthetic.styles import STYLE_PRESETS, STYLES

__all__ = ["STYLES", "STYLE_PRESETS", "SAMPLES_PER_WORLD", "generate_samples", "world_samples", "write_split"]
