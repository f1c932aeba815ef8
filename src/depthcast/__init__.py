"""depthcast: reproducible compendium of a thesis on self-supervised depth prediction and forecasting."""

__version__ = "0.1.0"
