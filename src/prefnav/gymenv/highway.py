"""highway-env (the `highway` extra) as a prefnav env: `prefnav.gymenv.highway:make_highway`.

HighwayEnv names its per-step reward terms in info["rewards"] (collision_reward, right_lane_reward,
high_speed_reward, on_road_reward), so prefnav generates drives, learns weights and trains on it like any env.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym

from prefnav.named_weights import HIGHWAY_FEATURES, highway_linear_weights

FACTORY = "prefnav.gymenv.highway:make_highway"
INSTALL_HINT = "highway-env is not installed: pip install 'prefnav[highway]' (or pip install highway-env)"


def make_highway(config: Mapping[str, Any] | None = None, env_id: str = "highway-fast-v0",
                 render_mode: str | None = None):
    """gymnasium.make(env_id, config=config) of a highway-env env (highway-fast-v0 by default), offering dt_s."""
    try:
        import highway_env  # noqa: F401  (registers the highway-env ids)
    except ImportError as exc:
        raise ImportError(INSTALL_HINT) from exc
    return HighwayTiming(gym.make(env_id, config=dict(config or {}), render_mode=render_mode))


class HighwayTiming(gym.Wrapper):
    """The env unchanged, plus `dt_s` (seconds per step: 1 / the config's policy_frequency) and what its reward
    terms mean, for a study's verdict and page (prefnav.set_meta): a crash must cost, leaving the road must cost;
    the lane and the speed a person prefers are theirs to say (no implied sign)."""

    implied_signs = {"collision_reward": -1, "right_lane_reward": 0, "high_speed_reward": 0, "on_road_reward": 1}
    wrong_sign_means = {"collision_reward": "pays for a crash", "on_road_reward": "pays for leaving the road"}
    feature_notes = {
        "collision_reward": "1 on the step the car crashes, so a negative weight penalises crashes",
        "right_lane_reward": "the lane index from 0 (leftmost) to 1 (rightmost) each step, so a positive weight "
                             "rewards keeping right",
        "high_speed_reward": "the speed scaled from 0 (20 m/s or slower) to 1 (30 m/s) each step, so a positive "
                             "weight rewards driving fast",
        "on_road_reward": "1 each step the car is on the road, so a positive weight rewards staying on it",
    }

    @property
    def dt_s(self) -> float:
        return 1.0 / float(self.env.unwrapped.config["policy_frequency"])


def default_weights(env) -> dict[str, float]:
    """The env's own (normalised) reward as weights over its named terms: exact while the car is on the road."""
    config = env.unwrapped.config
    if not config.get("normalize_reward", False):
        w = {name: float(config.get(name, 0.0)) for name in HIGHWAY_FEATURES}
        return w  # without normalisation the reward is Σ config[name] · term, times on_road_reward
    return dict(zip(HIGHWAY_FEATURES, highway_linear_weights(config), strict=True))
