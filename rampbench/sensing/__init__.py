"""Sensing: ground truth -> V2V channel (noise, latency, loss) -> Kalman -> ego view."""

from rampbench.sensing.sensor import MODES, Sensor, default_config
from rampbench.sensing.truth import N_STATE, STATE_FIELDS, TruthFrame

__all__ = ["MODES", "N_STATE", "STATE_FIELDS", "Sensor", "TruthFrame", "default_config"]
