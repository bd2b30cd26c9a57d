"""Watch a policy drive: one greedy episode as an animated GIF.

Every simulation step's frame is highway-env's own rendering (``rgb_array``), with
overlays drawn on it: the decision in force (upper / lower level for hierarchical
methods, the command for the others), the ego's speed and lanes, the waypoint the
controllers track, and the outcome on the last frames. GIFs come from Pillow (already
there for matplotlib), so no video codec is needed.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from rampbench.agents.base import Method
from rampbench.control.planner import LOWER_ACTIONS, UPPER_ACTIONS, decode
from rampbench.scenarios import RampEnv, make

OUTCOME_COLOURS = {"success": (40, 160, 60), "collision": (200, 40, 40)}


def decision_text(env: RampEnv, action) -> str:
    """The decision in words: hierarchical (upper, lower) or the command's values."""
    if env.config["action_mode"] == "hierarchical":
        upper, lower = decode(int(action))
        return f"{UPPER_ACTIONS[upper].replace('_', ' ')} / {LOWER_ACTIONS[lower]}"
    a = np.asarray(action, dtype=float).reshape(-1)
    change = "change" if a[0] > 0.5 else "keep"
    return f"{change}, lookahead {a[1]:.0f} m, {3.6 * a[2]:.0f} km/h"


def annotate(frame: np.ndarray, env: RampEnv, decision: str, outcome: str | None) -> Image.Image:
    """One frame with the overlays."""
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image)
    ego, lay = env.vehicle, env.layout
    viewer = env.viewer
    if viewer is not None:  # the waypoint the PID loops track, in the frame's pixels
        x, y = viewer.sim_surface.pos2pix(*ego.waypoint())
        draw.ellipse((x - 4, y - 4, x + 4, y + 4), outline=(255, 140, 0), width=2)
    lane, target = lay.lane_ids[ego.lane_index], lay.lane_ids[ego.target_lane_index]
    lines = [
        f"{lay.scenario}  t {env.time:4.1f} s  {3.6 * ego.speed:5.1f} km/h"
        f"  lane {lane} -> {target}",
        f"decision: {decision}",
    ]
    draw.rectangle((0, 0, 420, 30), fill=(255, 255, 255))
    draw.text((4, 2), "\n".join(lines), fill=(0, 0, 0))
    if outcome is not None:
        colour = OUTCOME_COLOURS.get(outcome, (200, 120, 0))
        draw.rectangle((0, image.height - 18, 160, image.height), fill=colour)
        draw.text((4, image.height - 16), outcome.upper(), fill=(255, 255, 255))
    return image


def render_episode(
    method: Method,
    scenario: str,
    seed: int,
    out: Path,
    env_config: dict | None = None,
    max_decisions: int | None = None,
    every: int = 1,
) -> dict:
    """Play one greedy episode of ``method`` and write it to ``out`` (.gif); returns
    {frames, decisions, outcome}. ``every``: keep every n-th simulation frame."""
    if out.suffix.lower() != ".gif":
        raise ValueError(f"{out}: only .gif is written (Pillow)")
    # SDL's offscreen driver renders without a display; its "dummy" one draws nothing
    os.environ.setdefault("SDL_VIDEODRIVER", "offscreen")
    env = make(scenario, {**(env_config or {}), "action_mode": method.action_mode},
               render_mode="rgb_array")  # fmt: skip
    frames: list[Image.Image] = []
    decision = ""
    steps = 0

    def capture(e: RampEnv) -> None:
        nonlocal steps
        steps += 1
        if steps % every == 0:
            frame = e.render()
            if frame is not None:
                frames.append(annotate(frame, e, decision, None))

    obs, info = env.reset(seed=seed)
    method.reset()
    env.frame_sink = capture
    decisions, done = 0, False
    while not done and (max_decisions is None or decisions < max_decisions):
        action = method.act(obs, deterministic=True)
        decision = decision_text(env, action)
        obs, _, terminated, truncated, info = env.step(action)
        decisions += 1
        done = terminated or truncated
    outcome = info["outcome"] if done else "cut short"
    last = env.render()
    if last is not None:  # hold the end for a second, with the outcome
        frames += [annotate(last, env, decision, outcome)] * 10
    env.close()
    if not frames or not np.asarray(frames[0]).any():
        raise RuntimeError(
            "the frames are blank (SDL_VIDEODRIVER=dummy draws nothing; unset it or use"
            " SDL_VIDEODRIVER=offscreen)"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    sim_ms = 1000.0 / env.config["simulation_frequency"]
    frames[0].save(out, save_all=True, append_images=frames[1:], duration=int(sim_ms * every),
                   loop=0, optimize=True)  # fmt: skip
    return {"frames": len(frames), "decisions": decisions, "outcome": outcome}
