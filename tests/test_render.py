"""rampbench render: a policy's episode as a GIF with the decision drawn on it."""

import numpy as np
from PIL import Image
from typer.testing import CliRunner

from rampbench.cli import app


def _frames(path):
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB")))
        return out


def test_render_a_short_episode_of_each_action_mode(tmp_path):
    for method in ("rule-based", "random"):  # command mode / hierarchical
        out = tmp_path / f"{method}.gif"
        result = CliRunner().invoke(app, [
            "render", "--method", method, "--scenario", "cut-out", "--seed", "10003",
            "--decisions", "4", "--every", "2", "--out", str(out),
        ])  # fmt: skip
        assert result.exit_code == 0, result.output
        frames = _frames(out)
        assert len(frames) >= 4 * 5 // 2  # 4 decisions of 5 simulation steps, every 2nd
        assert frames[0].shape[2] == 3 and frames[0].std() > 10  # the road, not a blank
        assert (frames[0] != frames[-1]).any()  # the scene moves


def test_render_refuses_what_it_cannot_write(tmp_path):
    bad = CliRunner().invoke(app, ["render", "--method", "random", "--scenario", "cut-in",
                                   "--out", str(tmp_path / "a.mp4")])  # fmt: skip
    assert bad.exit_code == 2 and ".gif" in bad.output
    none = CliRunner().invoke(app, ["render", "--out", str(tmp_path / "a.gif")])
    assert none.exit_code == 2 and "--run" in none.output
