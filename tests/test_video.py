"""GIFs of env episodes and spatial runs."""
from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest
from PIL import Image

import cdpr_env
from cdpr_env import video


def test_record_episode_writes_the_env_frames(tmp_path):
    env = gym.make("cdpr_env/CableRobot-v1", render_mode="rgb_array", episode_seconds=0.4)
    out = video.record_episode(env, tmp_path / "ep.gif", seed=0, every=2)
    with Image.open(out) as im:
        assert im.n_frames == 1 + 20 // 2 and im.size == env.render().shape[1::-1]
    # A policy is called with the observation; its actions reach the env.
    seen = []
    video.record_episode(env, tmp_path / "p.gif", lambda o: seen.append(o.shape) or np.full(5, 0.5, np.float32),
                         seed=1, max_steps=3)
    assert seen == [(33,)] * 3
    with pytest.raises(cdpr_env.InvalidParameterError, match="render_mode"):
        video.record_episode(gym.make("cdpr_env/CableRobot-v1"), tmp_path / "x.gif")
    env.close()


def test_spatial_run_as_a_gif_and_frame_errors(tmp_path, capsys):
    run = cdpr_env.simulate_robot("ipanema2", duration=1.0)
    out = video.animate_run(run, tmp_path / "s.gif", fps=5, speed=0.5, size=(3.0, 2.4))
    with Image.open(out) as im:
        assert im.n_frames == 10 and im.size == (300, 240)
    frame = video.spatial_frame(cdpr_env.robot_description("ipanema2")["true"]["anchors"], run.pose[0],
                                cdpr_env.robot_description("ipanema2")["true"]["attach"],
                                np.r_[run.tension[0][:7], 0.0])
    assert frame.dtype == np.uint8 and frame.shape[2] == 3 and frame.std() > 1
    for bad in ([], [np.zeros((4, 4, 3))] * 2 + [np.zeros((5, 4, 3))]):
        with pytest.raises(cdpr_env.InvalidParameterError, match="'frames'"):
            video.save_gif(bad, tmp_path / "b.gif")
    with pytest.raises(cdpr_env.InvalidParameterError, match="'fps'"):
        video.save_gif([np.zeros((4, 4, 3), np.uint8)], tmp_path / "b.gif", fps=0)
    from cdpr_env.cli import main

    assert main(["simulate", "--robot", "ipanema2", "--duration", "1", "--gif", str(tmp_path / "c.gif")]) == 0
    assert json.loads(capsys.readouterr().out)["t_end"] > 0.99
    with Image.open(tmp_path / "c.gif") as im:
        assert im.n_frames == 40
    assert main(["simulate", "--case", "B", "--duration", "0.1", "--gif", str(tmp_path / "d.gif")]) == 2
    assert "'gif'" in capsys.readouterr().err
