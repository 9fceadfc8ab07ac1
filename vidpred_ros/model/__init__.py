"""The paper's models: config, network, checkpoints, cost accounting."""

from vidpred_ros.model.config import KINDS, PRESETS, ModelConfig
from vidpred_ros.model.network import (
                                       CopyLastFrame,
                                       Prediction,
                                       Predictor,
                                       VideoPredictor,
                                       build_model,
                                       scheduled_sampling_count,
)

__all__ = ["KINDS", "PRESETS", "ModelConfig", "CopyLastFrame", "Prediction", "Predictor", "VideoPredictor",
           "build_model", "scheduled_sampling_count"]
