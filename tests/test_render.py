"""rampbench render: a policy's episode as a GIF with the decision drawn on it."""

import shutil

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
                                   "--out", str(tmp_path / "a.webm")])  # fmt: skip
    assert bad.exit_code == 2 and ".gif" in bad.output and ".mp4" in bad.output
    none = CliRunner().invoke(app, ["render", "--out", str(tmp_path / "a.gif")])
    assert none.exit_code == 2 and "--run" in none.output


def _near(frames, colour, tolerance=40):
    """Pixels of any frame within ``tolerance`` of ``colour`` (GIF palettes shift it)."""
    return sum(int((np.abs(f.astype(int) - colour).max(axis=2) < tolerance).sum()) for f in frames)


def test_render_draws_the_safety_field_and_the_attention(tmp_path, finished):
    """A trained PER-HRL run: its GAT weights become lines to the neighbours and the
    safety field shades the road; a method without attention draws no lines."""
    from rampbench.render import ATTENTION_COLOUR, FIELD_COLOUR

    out = tmp_path / "per-hrl.gif"
    result = CliRunner().invoke(app, ["render", "--run", str(finished), "--seed", "10003",
                                      "--decisions", "3", "--out", str(out)])  # fmt: skip
    assert result.exit_code == 0, result.output
    frames = _frames(out)
    assert _near(frames[6:], ATTENTION_COLOUR) > 50
    assert _near(frames[6:], (235, 150, 120), tolerance=45) > 100  # the field over grey road
    other = tmp_path / "rule-based.gif"
    args = ["--seed", "10003", "--decisions", "3", "--out", str(other)]
    CliRunner().invoke(app, ["render", "--method", "rule-based", "--scenario", "cut-in", *args])
    assert _near(_frames(other), ATTENTION_COLOUR, tolerance=20) == 0
    assert FIELD_COLOUR != ATTENTION_COLOUR


def test_report_videos_render_each_seed_0_per_hrl_run(tmp_path, monkeypatch):
    """`report --videos` renders evaluation episode 10000 of the seed-0 PER-HRL run of
    each scenario, and nothing else."""
    from pathlib import Path

    import rampbench.render
    from rampbench.report import load_runs
    from rampbench.report.figures import episode_gifs

    calls = []

    def record(run, out, seed, every):
        calls.append((run, out.name, seed))

    monkeypatch.setattr(rampbench.render, "render_run", record)
    root = tmp_path / "runs"
    shutil.copytree(Path(__file__).parent / "fixtures" / "report" / "runs", root)
    for folder in ("per-hrl/seed0", "per-hrl/seed1", "per-hrl+no-gat/seed0"):
        (root / "cut-in" / folder / "policy.pt").write_bytes(b"weights")
    written = episode_gifs(load_runs(root), tmp_path)
    assert [(c[0].parts[-3:], c[1], c[2]) for c in calls] == [
        (("cut-in", "per-hrl", "seed0"), "episode_cut-in.gif", 10_000)
    ]
    assert written == [tmp_path / "episode_cut-in.gif"]
    (root / "cut-in" / "per-hrl" / "seed0" / "policy.pt").unlink()  # no weights: no video
    assert episode_gifs(load_runs(root), tmp_path) == []


def test_render_an_mp4_players_open(tmp_path):
    """.mp4: H.264 in yuv420p through imageio's ffmpeg plugin, read back frame by frame."""
    import imageio.v2 as imageio

    out = tmp_path / "episode.mp4"
    result = CliRunner().invoke(app, [
        "render", "--method", "random", "--scenario", "cut-in", "--seed", "10003",
        "--decisions", "3", "--every", "2", "--out", str(out),
    ])  # fmt: skip
    assert result.exit_code == 0, result.output
    reader = imageio.get_reader(out, format="FFMPEG")
    meta = reader.get_meta_data()
    frames = [f for f in reader]
    reader.close()
    assert meta["codec"] == "h264" and meta["pix_fmt"].startswith("yuv420p")
    assert len(frames) >= 3 * 5 // 2 and frames[0].std() > 10
    assert not list(tmp_path.glob("*.tmp*"))
