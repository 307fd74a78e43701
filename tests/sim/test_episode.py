"""The shared episode contract (prefnav.sim.episode) with closed-form expectations."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from prefnav.config import strict_from_dict
from prefnav.features import FEATURE_NAMES, features_dict
from prefnav.sim.episode import (
    EGO_NAMES,
    MPS_TO_KMH,
    EpisodeState,
    Motion,
    StepResult,
    clip_action,
    draw_start_goal,
    ego_vector,
    episode_info,
    linear_reward,
    pair_ok_matrix,
    parse_reset_options,
    reset_state,
    reward_weights_tuple,
    step_episode,
)

RULES = SimpleNamespace(max_steps=10, timeout_steps=3, timeout_speed_kmh=1.0, success_radius_m=0.5,
                        v_low_kmh=25.0, v_high_kmh=50.0)
W = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6)
GOAL = (100.0, 0.0)
DT = 0.1


def step(state, x0, x1, v0=0.0, v1=10.0, collided=False, rules=RULES):
    return step_episode(state, Motion(x0, 0.0, v0, x1, 0.0, v1), (0.25, -0.5), GOAL, collided, DT, rules, W)


def test_reset_state_and_one_plain_step_in_closed_form():
    s0 = reset_state(0.0, 0.0, GOAL)
    assert s0 == EpisodeState(dist_to_goal_m=100.0)
    s1, outcome, term, trunc, phi, reward = step(s0, 0.0, 2.0, v0=5.0, v1=10.0)
    assert (outcome, term, trunc) == ("", False, False)
    speed_kmh = 10.0 * MPS_TO_KMH  # 36 km/h: inside the velocity band
    assert phi == (0.0, 0.0, 0.0, 0.0, 2.0, 0.0)
    assert reward == pytest.approx(W[4] * 2.0)
    assert s1 == EpisodeState(steps=1, slow_steps=0, prev_action=(0.25, -0.5), accel_mps2=(10.0 - 5.0) / DT,
                              disp_m=2.0, dist_to_goal_m=98.0, done=False)
    assert speed_kmh == pytest.approx(36.0)


@pytest.mark.parametrize(("v_mps", "expected"), [(5.0, 5.0 * 3.6 - 25.0), (20.0, 50.0 - 20.0 * 3.6), (10.0, 0.0)])
def test_velocity_feature_and_reward_is_w_dot_phi(v_mps, expected):
    _, _, _, _, phi, reward = step(reset_state(0.0, 0.0, GOAL), 0.0, 1.0, v1=v_mps)
    assert phi[5] == pytest.approx(expected)
    assert reward == pytest.approx(float(np.dot(W, phi)))


def test_outcome_order_collision_success_timeout_long_time():
    # A state where timeout and long_time both fire on the next step; the step reaches the goal.
    near = EpisodeState(steps=RULES.max_steps - 1, slow_steps=RULES.timeout_steps - 1, dist_to_goal_m=1.0)
    cases = [  # (collided, x1 reaches the goal, v1) -> outcome, one-hot index
        ((True, True, 0.0), "collision", 1),
        ((False, True, 0.0), "success", 0),
        ((False, False, 0.0), "timeout", 3),
        ((False, False, 10.0), "long_time", 2),
    ]
    for (collided, reach, v1), want, k in cases:
        s, outcome, term, trunc, phi, _ = step(near, 99.0, 100.2 if reach else 99.0, v1=v1, collided=collided)
        assert outcome == want
        assert term == (want in ("collision", "success")) and trunc == (want in ("timeout", "long_time"))
        assert s.done
        outcome_features = np.array(phi[:4])
        assert np.count_nonzero(outcome_features) == 1 and outcome_features[k] == (1.0, -3.0, -1.0, -1.0)[k]


def test_success_when_the_segment_passes_the_goal():
    s0 = reset_state(95.0, 0.0, GOAL)
    _, outcome, term, _, phi, _ = step(s0, 95.0, 105.0)  # overshoots: the end point is 5 m past the goal
    assert (outcome, term, phi[0]) == ("success", True, 1.0)
    assert phi[4] == pytest.approx(5.0 - 5.0)


def test_timeout_counter_counts_consecutive_slow_steps_and_resets():
    s = reset_state(0.0, 0.0, GOAL)
    slow_v = 0.5 / MPS_TO_KMH  # 0.5 km/h < timeout_speed_kmh
    s, outcome, *_ = step(s, 0.0, 0.0, v1=slow_v)
    s, outcome, *_ = step(s, 0.0, 0.0, v1=slow_v)
    assert (s.slow_steps, outcome) == (2, "")
    s, outcome, *_ = step(s, 0.0, 1.0, v1=5.0)  # a fast step resets the counter
    assert (s.slow_steps, outcome) == (0, "")
    for k in range(1, RULES.timeout_steps + 1):
        s, outcome, term, trunc, phi, _ = step(s, 1.0, 1.0, v1=slow_v)
        assert s.slow_steps == k
    assert (outcome, term, trunc, phi[3]) == ("timeout", False, True, -1.0)
    assert s.steps == 3 + RULES.timeout_steps


def test_long_time_truncation_exactly_at_max_steps():
    s = reset_state(0.0, 0.0, GOAL)
    for t in range(1, RULES.max_steps + 1):
        s, outcome, term, trunc, phi, _ = step(s, 0.0, 0.0, v1=10.0)
        assert s.steps == t
        assert (outcome == "long_time") == (t == RULES.max_steps) and trunc == (t == RULES.max_steps)
    assert (term, phi[2], s.done) == (False, -1.0, True)


def test_clip_action():
    assert clip_action(np.array([-3.0, 0.25])) == (-1.0, 0.25)
    assert clip_action([2.0, -2.0]) == (1.0, -1.0)
    with pytest.raises(ValueError, match="finite"):
        clip_action([np.nan, 0.0])


def test_info_layout():
    phi = (0.0, -3.0, 0.0, 0.0, 0.5, -1.0)
    info = episode_info("collision", 1.0, 2.0, 0.3, 4.0, 5.0, 7, 8, 9, phi)
    assert list(info) == ["features", "rewards", "phi", "outcome", "pos_m", "yaw_rad", "speed_kmh",
                          "dist_to_goal_m", "start", "goal", "step"]
    assert info["features"] == features_dict(np.array(phi)) and list(info["features"]) == list(FEATURE_NAMES)
    assert info["rewards"] is info["features"]  # HighwayEnv's name for the named per-step terms
    assert info["phi"].dtype == np.float64 and np.array_equal(info["phi"], phi)
    assert list(episode_info("", 1.0, 2.0, 0.3, 0.0, 5.0, 7, 8, 0)) == list(info)[3:]


def test_a_step_result_carries_the_new_state_and_the_reward_w_dot_phi():
    s0 = reset_state(0.0, 0.0, GOAL)
    res = step_episode(s0, Motion(0.0, 0.0, 5.0, 2.0, 0.0, 10.0), (0.25, -0.5), GOAL, False, DT, RULES, W)
    assert isinstance(res, StepResult) and res.state.steps == 1 and res.state.prev_action == (0.25, -0.5)
    assert res.state.accel_mps2 == pytest.approx((10.0 - 5.0) / DT) and res.state.disp_m == pytest.approx(2.0)
    assert res.reward == linear_reward(W, res.phi) == pytest.approx(float(np.dot(W, res.phi)))


def test_reward_weights_by_name_or_in_order():
    w, wt = reward_weights_tuple(dict(zip(FEATURE_NAMES[::-1], range(6, 0, -1), strict=True)))
    np.testing.assert_array_equal(w, [1, 2, 3, 4, 5, 6])
    assert wt == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert reward_weights_tuple([1, 2, 3, 4, 5, 6])[1] == wt
    with pytest.raises(ValueError, match=r"missing \['velocity'\]; extra \['speed'\]"):
        reward_weights_tuple({**dict(zip(FEATURE_NAMES[:5], range(5), strict=True)), "speed": 1.0})
    with pytest.raises(ValueError, match="finite numbers for the features"):
        reward_weights_tuple([1.0, 2.0])


def test_ego_vector_order_and_clipping():
    state = EpisodeState(prev_action=(0.5, -0.25), accel_mps2=2.0, disp_m=1.5, dist_to_goal_m=10.0)
    low, high = np.full(8, -1e3, np.float32), np.full(8, 1e3, np.float32)
    ego = ego_vector((0.0, 0.0, np.pi / 2, 2.0), (10.0, 0.0), state, low, high)
    want = {"speed_kmh": 7.2, "displacement_m": 1.5, "accel_mps2": 2.0, "dist_to_goal_m": 10.0, "goal_cos": 0.0,
            "goal_sin": -1.0, "prev_steer": 0.5, "prev_throttle_brake": -0.25}
    assert ego.dtype == np.float32
    np.testing.assert_allclose(ego, [want[n] for n in EGO_NAMES], atol=1e-6)
    high[0] = 5.0
    assert ego_vector((0.0, 0.0, 0.0, 2.0), (10.0, 0.0), state, low, high)[0] == 5.0


def test_reset_options_and_start_goal_drawing():
    xy = np.array([[0.0, 0.0], [50.0, 0.0], [0.0, 60.0], [1.0, 0.0]])
    ok = pair_ok_matrix(xy, 40.0)
    assert ok.tolist() == [[False, True, True, False], [True, False, True, True],
                           [True, True, False, True], [False, True, True, False]]
    rng = np.random.default_rng(0)
    for _ in range(20):
        s, g = draw_start_goal(rng, ok, None, None, 40.0)
        assert ok[s, g]
        assert ok[0, draw_start_goal(rng, ok, 0, None, 40.0)[1]]
        assert ok[draw_start_goal(rng, ok, None, 1, 40.0)[0], 1]
    assert draw_start_goal(rng, ok, 0, 3, 40.0) == (0, 3)  # both given: taken as they are
    with pytest.raises(KeyError, match="no spawn point"):
        draw_start_goal(rng, np.zeros((2, 2), bool), 0, None, 40.0, KeyError)
    assert parse_reset_options(None) == (None, None)
    assert parse_reset_options({"start": np.int64(2), "goal": None}, 4) == (2, None)
    with pytest.raises(ValueError, match="unknown reset options"):
        parse_reset_options({"begin": 1})
    with pytest.raises(ValueError, match="out of range"):
        parse_reset_options({"start": 4}, 4)
    with pytest.raises(ValueError, match="must differ"):
        parse_reset_options({"start": 1, "goal": 1}, 4)


def test_strict_from_dict_messages():
    @dataclasses.dataclass
    class Cfg:
        a: int = 1

    assert strict_from_dict(Cfg, {"a": 2}) == Cfg(2)
    with pytest.raises(ValueError, match=r"^unknown Cfg keys \['b'\]; known: \['a'\]$"):
        strict_from_dict(Cfg, {"b": 2})
    with pytest.raises(ValueError, match=r"^unknown my config keys: \['b'\]$"):
        strict_from_dict(Cfg, {"b": 2}, "my config", list_known=False)
