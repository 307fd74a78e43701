"""rl.route_guidance and RouteObservation: the route's points ahead in the car's frame, followed in order, and the
same points along the driven path for a relabelled goal: for a car that drives its route they are the env's own."""

import numpy as np
import pytest

from prefnav.named_weights import get_preset
from prefnav.policies.modular import DriverParams, ModularDriver
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.models import goal_layout
from prefnav.rl.relabel import GoalLayout, GoalRelabelBuffer, GoalRelabelHistoryBuffer
from prefnav.rl.route_guidance import (
    GUIDANCE_CLIP,
    arc_lengths_m,
    check_ahead_m,
    driven_points,
    guidance_inputs,
    point_at,
    progress_m,
)

W = tuple(float(v) for v in get_preset("navigator").values)
TOWN = {"blocks": (2, 2), "max_steps": 400, "success_radius_m": 0.5}
AHEAD = (8.0, 20.0)


def test_points_along_a_polyline_and_in_the_cars_frame():
    path = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])
    cum = arc_lengths_m(path)
    assert cum.tolist() == [0.0, 10.0, 20.0]
    np.testing.assert_allclose(point_at(path, cum, np.array([-1.0, 4.0, 15.0, 99.0])),
                               [[0, 0], [4, 0], [10, 5], [10, 10]])
    # a car at the origin facing +y sees (10, 0) ahead at L = 10 as 10 m to its right; (0, 10) as straight ahead
    pose = np.array([0.0, 0.0, np.pi / 2])
    g = guidance_inputs(pose, np.array([[10.0, 0.0], [0.0, 10.0]]), (10.0, 10.0))
    np.testing.assert_allclose(g, [0.0, -1.0, 1.0, 0.0], atol=1e-6)
    far = guidance_inputs(pose, np.array([[0.0, 100.0]]), (10.0,))
    np.testing.assert_allclose(far, [GUIDANCE_CLIP, 0.0], atol=1e-6)  # clipped off the route


def test_progress_follows_a_route_that_comes_back_past_a_place_in_order():
    # out along y = 0 and back along y = 3.5 (the road's other lane), points every metre
    out = np.stack([np.arange(0.0, 51.0), np.zeros(51)], 1)
    path = np.vstack([out, [[50.0, 3.5]], out[::-1] + [0.0, 3.5]])
    cum = arc_lengths_m(path)
    at = 0.0
    for x in np.arange(0.0, 50.0, 2.0):  # out, facing +x
        at = progress_m(path, cum, np.array([x, 0.5, 0.0]), at)
    assert at == pytest.approx(48.0, abs=0.1)
    for x in np.arange(48.0, 20.0, -2.0):  # back, facing -x, drifted 2 m toward the way out: nearer to it
        at = progress_m(path, cum, np.array([x, 1.5, np.pi]), at)
    assert at == pytest.approx(53.5 + 28.0, abs=0.1)  # on the way back, not on the way out
    # 4 m off the way out but facing the way back's direction: on the way back
    assert progress_m(path, cum, np.array([10.0, -0.5, np.pi]), 0.0) == pytest.approx(53.5 + 40.0)


def test_a_car_far_off_its_route_rejoins_it_at_the_nearest_point():
    path = np.stack([np.zeros(201), np.arange(0.0, 201.0)], 1)  # north along x = 0
    cum = arc_lengths_m(path)
    assert progress_m(path, cum, np.array([1.0, 150.0, np.pi / 2]), 0.0) == pytest.approx(150.0)  # beyond the window
    assert progress_m(path, cum, np.array([2.0, 30.0, 1.2]), 0.0) == pytest.approx(30.0)  # within it
    assert progress_m(path, cum, np.array([2.0, 70.0, -np.pi / 2]), 60.0) == pytest.approx(70.0)  # facing back


@pytest.mark.parametrize("bad", [(0.0,), (-5.0,), (10.0, 10.0), (20.0, 10.0), (float("inf"),)])
def test_distances_must_be_positive_and_increasing(bad):
    with pytest.raises(ValueError, match="route guidance"):
        check_ahead_m(bad)
    with pytest.raises(ValueError, match="route guidance"):
        EnvConfig(town=TOWN, route_ahead_m=bad)
    with pytest.raises(ValueError, match="not for a Gymnasium env"):
        EnvConfig(kind="gym", factory="x:y", route_ahead_m=(5.0,))


def test_driven_points_match_a_walk_along_the_path_across_the_rings_end():
    rng = np.random.default_rng(3)
    n = 40
    pos = np.cumsum(rng.uniform(-1, 2, size=(n + 1, 2)), axis=0)
    start_at = 31  # the episode is written from ring index 31 on and wraps round to the start
    ring_b, ring_a, ring_arc = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros(n)
    seg = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    for t in range(n):
        j = (start_at + t) % n
        ring_b[j], ring_a[j], ring_arc[j] = pos[t], pos[t + 1], seg[: t + 1].sum()
    cum = arc_lengths_m(pos)
    steps = rng.integers(0, n, 200)
    goal_steps = np.minimum(steps + rng.integers(0, n, 200), n - 1)
    at = cum[steps] + rng.uniform(0, 1, 200) * seg[steps]  # somewhere along each start step
    got = driven_points(ring_b, ring_a, ring_arc, (start_at + steps) % n, goal_steps - steps, at, AHEAD)
    for b in range(200):  # walk the polyline of the positions up to the goal's, past the goal: the goal
        sub, sub_cum = pos[: goal_steps[b] + 2], cum[: goal_steps[b] + 2]
        np.testing.assert_allclose(got[b], point_at(sub, sub_cum, at[b] + np.array(AHEAD)), atol=1e-9)


def _route_episode(seed: int, history_len: int = 0):
    """The modular driver drives one episode of the town with route guidance; (env, obs, infos, actions)."""
    spec = EnvSpec(env=EnvConfig(town=TOWN, route_ahead_m=AHEAD), w_raw=W, reward_scale=10.0,
                   history_len=history_len)
    env = make_env(spec, monitor=False)
    obs, _ = env.reset(seed=seed)
    driver = ModularDriver(np.random.default_rng(0), DriverParams(target_speed_kmh=25.0))
    driver.reset(env.unwrapped)
    out, infos, acts = [obs], [], []
    done = False
    while not done:
        a = np.asarray(driver.act(obs, env.unwrapped), dtype=np.float32)
        obs, _, term, trunc, info = env.step(a)
        out.append(obs)
        infos.append(info)
        acts.append(a)
        done = term or trunc
    return spec, env, out, infos, acts


def test_the_state_carries_the_routes_points_ahead_and_keeps_the_ego_vector_last():
    spec, env, obs, infos, _ = _route_episode(2)
    plain = make_env(EnvSpec(env=EnvConfig(town=TOWN), w_raw=W, reward_scale=10.0), monitor=False)
    plain_obs, _ = plain.reset(seed=2)
    layout = goal_layout(spec, env.observation_space)
    assert env.observation_space.shape == (plain.observation_space.shape[0] + 2 * len(AHEAD),)
    assert layout.route_columns == list(range(layout.offset - 4, layout.offset))
    np.testing.assert_allclose(obs[0][layout.offset:], plain_obs[layout.offset - 4:])  # the same ego vector, last
    g = np.array(obs)[:, layout.route_columns]
    assert infos[-1]["outcome"] == "success"
    assert np.median(g[:, 0]) > 0.9 and np.median(g[:, 2]) > 0.8  # the route runs ahead of a car that follows it
    assert np.abs(g).max() <= GUIDANCE_CLIP


@pytest.mark.parametrize("history_len", [0, 3])
def test_relabelling_with_the_reached_goal_gives_back_the_envs_guidance(history_len):
    """The modular driver follows its route to the goal, so the driven path to that goal is the route: relabelled
    with the goal it reached, every state's guidance is (nearly) the env's own."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    spec, env, obs, infos, acts = _route_episode(2, history_len)
    vec = DummyVecEnv([lambda: env])
    layout = goal_layout(spec, env.observation_space)
    cls = GoalRelabelHistoryBuffer if history_len else GoalRelabelBuffer
    buf = cls(1000, vec.observation_space, vec.action_space, device="cpu", layout=layout, fraction=1.0, seed=1)
    for t, info in enumerate(infos):
        buf.add(obs[t][None], obs[t + 1][None], acts[t][None], np.zeros(1), np.array([t == len(infos) - 1]), [info])
    n = len(infos)
    i, e = np.arange(n), np.zeros(n, dtype=np.int64)
    goals = np.broadcast_to(buf.pose_after[n - 1, 0, :2], (n, 2))
    o, x = buf._states(i, e)
    o2, x2 = buf._relabel_states(o.copy(), x.copy(), i, e, goals, n - 1 - i)
    route = layout.route_columns
    assert np.abs(o2[..., route] - o[..., route]).max() < 0.15  # path-following error over 8 and 20 m
    assert np.abs(x2[..., route] - x[..., route]).max() < 0.15
    assert np.median(np.abs(o2[..., route] - o[..., route])) < 0.02
    if history_len:  # the next window is the window one step on: its frames are the same frames' guidance
        np.testing.assert_allclose(x2[1:-1, :-1][..., route], o2[2:, :-1][..., route], atol=1e-6)
    # a goal halfway: the guidance points along the way the car drove there, and is the goal itself past it
    k = n // 2
    half = np.broadcast_to(buf.pose_after[k, 0, :2], (k + 1, 2))
    oh, _ = buf._relabel_states(*buf._states(i[: k + 1], e[: k + 1]), i[: k + 1], e[: k + 1], half, k - i[: k + 1])
    last = oh[-1, -1] if history_len else oh[-1]
    pose = buf.pose_before[k, 0]
    want = guidance_inputs(pose, np.broadcast_to(half[0], (2, 2)), AHEAD)
    np.testing.assert_allclose(last[route], want, atol=1e-6)


def test_the_layout_needs_room_for_the_guidance():
    with pytest.raises(ValueError, match="route guidance points"):
        GoalLayout(offset=3, w_raw=W, reward_scale=1.0, success_radius_m=0.5, route_ahead_m=AHEAD)


@pytest.mark.parametrize("algo", ["sac", "drlndt"])
def test_a_run_trains_and_evaluates_with_guidance_and_relabelled_goals(tmp_path, tiny_config, algo):
    from prefnav.features import PAPER_LEARNED_WEIGHTS
    from prefnav.rl.evaluate import evaluate_run
    from prefnav.rl.run_folder import read_run
    from prefnav.rl.train import train
    from prefnav.rl.train_config import with_overrides

    config = with_overrides(tiny_config, agent={"algo": algo, "steps": 120, "relabel": 0.5},
                            env={"route_ahead_m": AHEAD}, eval={"eval_freq": 120, "checkpoint_freq": 120})
    out = tmp_path / "run"
    train(config, PAPER_LEARNED_WEIGHTS, out)
    assert read_run(out).config.env.route_ahead_m == AHEAD  # config.json keeps it
    result = evaluate_run(out / "final_model.zip", 1, 5, tmp_path / "eval")
    assert result["n_episodes"] == 1
