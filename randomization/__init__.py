"""Walk-These-Ways domain randomization: plain configuration and pure sampling functions."""

from .config import PRESETS, Param, RandomizationConfig, RandomizationError, load_randomization
from .sample import model_fields, resample, sample_params

__all__ = [
    "PRESETS",
    "Param",
    "RandomizationConfig",
    "RandomizationError",
    "load_randomization",
    "model_fields",
    "resample",
    "sample_params",
]
