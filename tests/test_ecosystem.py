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


def _readme_blocks(language: str) -> list[str]:
    from pathlib import Path

    text = (Path(__file__).parents[1] / "README.md").read_text(encoding="utf-8")
    return [b.split("\n", 1)[1] for b in text.split("```")[1::2] if b.startswith(language)]


def test_the_readme_method_example_drives_an_episode():
    """The README's "add your own method" class, as printed, plays a whole episode
    through the evaluation path (the mask indices it reads are the planner's)."""
    from rampbench.config import EnvSettings
    from rampbench.control.planner import LANE_CHANGE, LANE_KEEP, encode
    from rampbench.evaluation import make_env, run_episode

    block = next(b for b in _readme_blocks("python") if "class AlwaysChange" in b)
    namespace: dict = {}
    exec(block, namespace)  # noqa: S102 - the README's own text
    cls = namespace["AlwaysChange"]
    assert (encode(LANE_CHANGE, 1), encode(LANE_KEEP, 1)) == (4, 1)
    env = make_env(EnvSettings(scenario="cut-in"), cls.action_mode)
    method = cls(env.observation_space, env.action_space)
    row, _ = run_episode(env, method, seed=10_000)
    assert row["outcome"] in ("success", "collision", "timeout", "off_road")
    assert row["lane_changes"] >= 1 or row["outcome"] != "success"


def test_the_readme_headline_is_the_committed_report():
    """The README's headline block is the headline.md of the results root the README
    names (`rampbench report --root ROOT --readme README.md`) as `rampbench report`
    writes it (tests/test_report.py checks that file regenerates from the folders)."""
    import re
    from pathlib import Path

    from rampbench.report.headline import splice_headline

    root = Path(__file__).parents[1]
    readme = (root / "README.md").read_text(encoding="utf-8")
    named = re.search(r"rampbench report --root (\S+) --readme README\.md", readme)
    assert named, "the README names the root its headline comes from"
    headline = (root / named.group(1) / "headline.md").read_text(encoding="utf-8")
    assert splice_headline(readme, headline) == readme
