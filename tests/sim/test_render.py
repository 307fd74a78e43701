"""Top-down renders, re-simulation of stored episodes and GIF output."""

import imageio.v2 as imageio
import numpy as np

from prefnav.sim.env import TownConfig, TownEnv
from prefnav.sim.render import side_by_side, topdown_image, write_gif
from prefnav.sim.replay import render_trajectory_frames, replay_poses
from prefnav.sim.town import TownSpec, build_town


def test_topdown_draws_path_car_and_markers():
    town = build_town(TownSpec())
    plain = topdown_image(town, width_px=256)
    marked = topdown_image(town, path=town.spawn[:5, :2], car_state=town.spawn[0], start=town.spawn[0],
                           goal=town.spawn[9], width_px=256)
    assert plain.shape == marked.shape and plain.shape[1] == 256 and plain.dtype == np.uint8
    assert (plain != marked).any(axis=2).sum() > 50


def test_resimulation_reproduces_positions_and_writes_gif(tmp_path):
    cfg = TownConfig(camera=False, max_steps=40)
    env = TownEnv(cfg)
    env.reset(seed=4)
    rng = np.random.default_rng(1)
    actions, pos = [], []
    for _ in range(40):
        a = np.array([rng.uniform(-0.2, 0.2), 0.6], dtype=np.float32)
        _, _, term, trunc, info = env.step(a)
        actions.append(a)
        pos.append(info["pos_m"])
        if term or trunc:
            break
    top, cam = render_trajectory_frames(cfg.to_dict(), env.start_index, env.goal_index, np.array(actions),
                                        width_px=200, camera_hw=(32, 32))
    assert len(top) == len(cam) == len(actions) + 1
    assert cam[0].shape == (32, 32, 3)
    # the car moves in the top-down frames
    assert (top[0] != top[-1]).any()
    re_env = TownEnv(cfg)
    re_env.reset(options={"start": env.start_index, "goal": env.goal_index})
    for a, p in zip(actions, pos, strict=True):
        _, _, _, _, info = re_env.step(a)
        assert np.array_equal(info["pos_m"], p)
    poses = replay_poses(TownEnv(cfg), env.start_index, env.goal_index, np.array(actions))
    assert poses.shape == (len(actions) + 1, 4) and np.array_equal(poses[1:, :2], np.array(pos))
    gif = write_gif(side_by_side(top[:5], cam[:5]), tmp_path / "ep.gif")
    frames = imageio.mimread(gif)
    assert len(frames) == 5 and frames[0].shape[1] > 200
