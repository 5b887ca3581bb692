"""Model configuration (torch-free) and, with the ``train`` extra, the torch network."""

from rapt.model.config import PRESETS, ModelConfig, parameter_count, preset

__all__ = ["PRESETS", "ModelConfig", "parameter_count", "preset"]
