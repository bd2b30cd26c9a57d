"""The environments as other tools expect them: registered by ``import rampbench``, and
trainable by Stable-Baselines3 unchanged."""

import subprocess
import sys

import gymnasium as gym
import pytest
from gymnasium.utils.env_checker import check_env


def test_import_rampbench_registers_both_environments():
    code = (
        "import gymnasium as gym, rampbench\n"
        "from gymnasium.utils.env_checker import check_env\n"
        "for env_id, scenario in (('rampbench/CutIn-v0', 'cut-in'),"
        " ('rampbench/CutOut-v0', 'cut-out')):\n"
        "    env = gym.make(env_id)\n"
        "    check_env(env.unwrapped, skip_render_check=True)\n"
        "    assert env.unwrapped.SCENARIO == scenario\n"
        "print('ok')\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


@pytest.mark.parametrize("env_id", ["rampbench/CutIn-v0", "rampbench/CutOut-v0"])
def test_stable_baselines3_dqn_trains_on_the_environment(env_id):
    sb3 = pytest.importorskip("stable_baselines3")
    import rampbench  # noqa: F401

    env = gym.make(env_id)
    check_env(env.unwrapped, skip_render_check=True)
    model = sb3.DQN("MultiInputPolicy", env, learning_starts=50, buffer_size=500,
                    train_freq=4, seed=0, device="cpu")  # fmt: skip
    model.learn(200)
    obs, _ = env.reset(seed=1)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(int(action))
