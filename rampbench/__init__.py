"""rampbench: evaluation and ablation toolkit for RL lane-change policies at highway ramps.

Importing the package registers the two environments with gymnasium (lazily: the
scenario modules load on the first ``gym.make``)::

    import gymnasium as gym
    import rampbench  # noqa: F401

    env = gym.make("rampbench/CutIn-v0")
"""

from rampbench.runtime import libm_transcendentals as _libm_transcendentals

_libm_transcendentals()  # before numpy loads (gymnasium loads it): rampbench.runtime

import gymnasium as _gym  # noqa: E402

__version__ = "0.1.0"

ENV_ENTRY_POINTS = {
    "rampbench/CutIn-v0": "rampbench.scenarios.ramp_env:CutInEnv",
    "rampbench/CutOut-v0": "rampbench.scenarios.ramp_env:CutOutEnv",
}

for _id, _entry_point in ENV_ENTRY_POINTS.items():
    if _id not in _gym.registry:
        _gym.register(id=_id, entry_point=_entry_point)
