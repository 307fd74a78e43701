"""Gymnasium wrappers: reward r_t = w_raw·φ_t by name, outcome, [VAE latent, ego] state, the DRLNDT history window."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from prefnav.features import FEATURE_NAMES
from prefnav.gymenv.features import FeatureReader, episode_outcome
from prefnav.rl.route_guidance import arc_lengths_m, check_ahead_m, progress_m, route_inputs
from prefnav.rl.routes import route_lengths, route_path
from prefnav.sim.ranges import RANGE_MAX_M, beam_angles, free_ranges_m

# Divisors that bring the ego vector near unit scale for the networks (names not listed are left as they are).
EGO_SCALE: dict[str, float] = {
    "speed_kmh": 50.0,
    "displacement_m": 2.5,
    "accel_mps2": 7.0,
    "dist_to_goal_m": 100.0,
}


class LinearReward(gym.Wrapper):
    """Reward `scale · Σ_i w_raw[i] · φ_t[name_i]`, φ_t read by name from the step's info (info["rewards"], or
    info["phi"] in `env_names` order); w_raw None keeps the env's own reward (times scale).

    info gets `env_reward` (the env's own), `phi` (φ_t in `feature_names` order), `weighted_rewards` (name →
    w_i · φ_i) and `reward` (the sum, times scale): the named terms and their weighted sum, as HighwayEnv's."""

    def __init__(self, env: gym.Env, w_raw: np.ndarray | None, scale: float = 1.0,
                 feature_names: Sequence[str] = FEATURE_NAMES, env_names: Sequence[str] | None = None):
        super().__init__(env)
        self.scale = float(scale)
        self.w_raw = None if w_raw is None else np.asarray(w_raw, dtype=np.float64)
        self.feature_names = tuple(feature_names)
        if self.w_raw is not None and self.w_raw.shape != (len(self.feature_names),):
            raise ValueError(f"{self.w_raw.size} weights for the features {list(self.feature_names)}")
        self.read = FeatureReader(self.feature_names, env_names) if self.w_raw is not None else None

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["env_reward"] = float(reward)
        if self.read is None:
            r = self.scale * float(reward)
        else:
            phi = self.read(info)
            terms = self.w_raw * phi
            info["phi"] = phi
            info["weighted_rewards"] = dict(zip(self.feature_names, terms.tolist(), strict=True))
            r = self.scale * float(terms.sum())
            if not math.isfinite(r):
                raise ValueError(f"the reward is not finite: φ_t = {info['weighted_rewards']}")
        info["reward"] = r
        return obs, r, terminated, truncated, info


class PoseInfo(gym.Wrapper):
    """info["pose_before"] = (x_m, y_m, yaw_rad) of the car before the step (the env's `car_state`), and
    info["env_action"]: the action the env itself received (after every action wrapper above this one)."""

    def step(self, action):
        x, y, yaw, _ = self.env.unwrapped.car_state
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["pose_before"] = (float(x), float(y), float(yaw))
        info["env_action"] = np.asarray(action, dtype=np.float32).copy()
        return obs, reward, terminated, truncated, info


class EpisodeOutcome(gym.Wrapper):
    """info["outcome"] on every step: the env's own, else "" while running, then collision / success /
    terminated / truncated (gymenv.features.episode_outcome)."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["outcome"] = episode_outcome(info, terminated, truncated)
        return obs, reward, terminated, truncated, info


class StateObservation(gym.ObservationWrapper):
    """Dict(camera, ego) → flat float32 [encoder(camera), ego / EGO_SCALE]; ego only when `encoder` is None."""

    def __init__(self, env: gym.Env, ego_names: Sequence[str], encoder: Callable[[np.ndarray], np.ndarray] | None,
                 latent_dim: int = 0, ego_scale: Mapping[str, float] = EGO_SCALE):
        super().__init__(env)
        ego_space = env.observation_space["ego"]
        if ego_space.shape != (len(ego_names),):
            raise ValueError(f"ego has shape {ego_space.shape}, expected {len(ego_names)} names")
        if encoder is not None and "camera" not in env.observation_space.spaces:
            raise ValueError("a VAE encoder needs the camera; build the town with camera=True")
        self.encoder = encoder
        self.latent_dim = latent_dim if encoder is not None else 0
        self._ego_div = np.array([ego_scale.get(n, 1.0) for n in ego_names], dtype=np.float32)
        d = self.latent_dim + len(ego_names)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(d,), dtype=np.float32)

    def observation(self, observation):
        ego = np.asarray(observation["ego"], dtype=np.float32) / self._ego_div
        if self.encoder is None:
            return ego
        z = np.asarray(self.encoder(observation["camera"]), dtype=np.float32).reshape(-1)
        return np.concatenate([z, ego])


class RangeObservation(gym.ObservationWrapper):
    """[latent, ego] → [latent, ranges / max_m, ego]: `n_beams` free distances from the car to the nearest
    non-drivable pixel over the half plane ahead (sim.ranges), on an embedded town's map. The ego vector stays last,
    where goal relabelling finds it."""

    def __init__(self, env: gym.Env, n_beams: int, n_ego: int, max_m: float = RANGE_MAX_M):
        super().__init__(env)
        town = getattr(env.unwrapped, "town", None)
        if getattr(town, "blocked", None) is None:
            raise ValueError(f"range beams need an embedded town's drivable map; {type(env.unwrapped).__name__} has "
                             "none (use the camera on CARLA)")
        (d,) = env.observation_space.shape
        if not 0 < n_ego <= d:
            raise ValueError(f"n_ego must be in 1 .. {d}, got {n_ego}")
        self.blocked, self.mpp = town.blocked, float(town.mpp)
        self.angles, self.max_m, self.n_ego = beam_angles(n_beams), float(max_m), int(n_ego)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(d + n_beams,), dtype=np.float32)

    def observation(self, observation):
        x, y, yaw, _ = self.env.unwrapped.car_state
        r = free_ranges_m(self.blocked, self.mpp, float(x), float(y), float(yaw), self.angles, self.max_m)
        obs = np.asarray(observation, dtype=np.float32)
        return np.concatenate([obs[:-self.n_ego], (r / self.max_m).astype(np.float32), obs[-self.n_ego:]])


class RouteObservation(gym.Wrapper):
    """[..., ego] → [..., guidance, ego]: for each distance L in `ahead_m`, the point L metres further along the
    modular driver's route to the goal than the car's progress on it, as (forward, left) / L in the car's frame
    (rl.route_guidance); the straight line to the goal where the town has no route. The ego vector stays last,
    where goal relabelling finds it."""

    def __init__(self, env: gym.Env, ahead_m: Sequence[float], n_ego: int):
        super().__init__(env)
        base = env.unwrapped
        if getattr(base, "town", None) is None or not hasattr(base, "start_index"):
            raise ValueError(f"route guidance needs an embedded town's road graph; {type(base).__name__} has none")
        (d,) = env.observation_space.shape
        if not 0 < n_ego <= d:
            raise ValueError(f"n_ego must be in 1 .. {d}, got {n_ego}")
        self.ahead_m, self.n_ego = check_ahead_m(ahead_m), int(n_ego)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(d + 2 * len(self.ahead_m),), dtype=np.float32)
        self._path = np.zeros((1, 2))
        self._cum = np.zeros(1)
        self._at_m = 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        base = self.env.unwrapped
        path = route_path(base.town, base.start_index, base.goal_index)
        if path is None:
            path = np.stack([base.town.spawn[base.start_index, :2], np.asarray(base.goal_xy, dtype=np.float64)])
        self._path, self._cum, self._at_m = np.asarray(path, dtype=np.float64), arc_lengths_m(path), 0.0
        return self._with_guidance(obs), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._with_guidance(obs), reward, terminated, truncated, info

    def _with_guidance(self, observation) -> np.ndarray:
        x, y, yaw, _ = self.env.unwrapped.car_state
        pose = np.array([x, y, yaw], dtype=np.float64)
        self._at_m = progress_m(self._path, self._cum, pose, self._at_m)
        g = route_inputs(self._path, self._cum, pose, self._at_m, self.ahead_m)
        obs = np.asarray(observation, dtype=np.float32)
        return np.concatenate([obs[:-self.n_ego], g, obs[-self.n_ego:]])


class HistoryObservation(gym.Wrapper):
    """Observation = the last n frames [state, previous action, valid], oldest first, zero-padded before reset.

    The last column is 1 for real frames and 0 for padding; the transformer masks padding out and the history
    replay buffer stores only the newest frame of each step.
    """

    def __init__(self, env: gym.Env, history_len: int):
        super().__init__(env)
        if history_len < 1:
            raise ValueError(f"history_len must be >= 1, got {history_len}")
        (d_state,) = env.observation_space.shape
        (d_action,) = env.action_space.shape
        self.n = history_len
        self.d_state, self.d_action = d_state, d_action
        self.d_frame = d_state + d_action + 1
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(self.n, self.d_frame), dtype=np.float32)
        self._window = np.zeros((self.n, self.d_frame), dtype=np.float32)

    def _push(self, state: np.ndarray, prev_action: np.ndarray) -> np.ndarray:
        self._window[:-1] = self._window[1:]
        self._window[-1, : self.d_state] = state
        self._window[-1, self.d_state: -1] = prev_action
        self._window[-1, -1] = 1.0
        return self._window.copy()

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._window[:] = 0.0
        return self._push(obs, np.zeros(self.d_action, dtype=np.float32)), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        a = np.clip(np.asarray(action, dtype=np.float32), self.action_space.low, self.action_space.high)
        return self._push(obs, a), reward, terminated, truncated, info


class BoundedPairs(gym.Wrapper):
    """Reset draws (start, goal) uniformly from the spawn pairs whose route length is in [lo, hi] metres.

    The draw uses the env's own seeded `np_random` (so `reset(seed=k)` is reproducible); explicit
    `options={"start", "goal"}` pass through unchanged. Used by the cpu preset to bound task difficulty; the
    same bound applies to every policy and to its evaluation.
    """

    def __init__(self, env: gym.Env, max_route_m: float, min_route_m: float = 0.0):
        super().__init__(env)
        if not 0 <= min_route_m < max_route_m:
            raise ValueError(f"need 0 <= min_route_m < max_route_m, got {min_route_m}, {max_route_m}")
        lengths = route_lengths(env.unwrapped.town)
        self.pairs = np.argwhere((lengths >= min_route_m) & (lengths <= max_route_m))
        if len(self.pairs) == 0:
            raise ValueError(f"no spawn pair has a route of {min_route_m}..{max_route_m} m in this town")
        self.route_m = lengths[self.pairs[:, 0], self.pairs[:, 1]]

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        return reset_among(self.env, self.pairs, seed, options)


def reset_among(env: gym.Env, pairs: np.ndarray, seed: int | None, options: dict | None):
    """env.reset on a (start, goal) row of `pairs` drawn with the env's own seeded np_random (reset(seed=k)
    repeats); explicit start / goal options, or no pairs, reset as the env does."""
    if not len(pairs) or (options and ("start" in options or "goal" in options)):
        return env.reset(seed=seed, options=options)
    if seed is not None:
        env.unwrapped.np_random, _ = gym.utils.seeding.np_random(seed)
    k = int(env.unwrapped.np_random.integers(len(pairs)))
    start, goal = (int(v) for v in pairs[k])
    return env.reset(options={**(options or {}), "start": start, "goal": goal})


class PixelEncoder:
    """Camera frame → its lower `rows` fraction, grayscale, area-downsampled to size×size, in [0, 1], flattened.

    A training-free alternative to the VAE latent for CPU budgets (the road edges are what matter).
    """

    def __init__(self, size: int = 12, rows: float = 0.5):
        if size < 2 or not 0 < rows <= 1:
            raise ValueError(f"need size >= 2 and 0 < rows <= 1, got {size}, {rows}")
        self.size, self.rows = int(size), float(rows)
        self.latent_dim = self.size * self.size

    def __call__(self, frame: np.ndarray) -> np.ndarray:
        import cv2

        img = np.asarray(frame)
        h = img.shape[0]
        img = img[h - max(1, int(round(h * self.rows))):]
        gray = cv2.cvtColor(img, cv2.COLOR_RGB2GRAY)
        small = cv2.resize(gray, (self.size, self.size), interpolation=cv2.INTER_AREA)
        return small.astype(np.float32).reshape(-1) / 255.0


class ThrottleRange(gym.ActionWrapper):
    """Map the agent's throttle_brake a in [-1, 1] linearly onto [min_tb, 1] (steer unchanged).

    With min_tb = -0.5 the centre of the action range (a = 0, where a fresh SAC policy and uniform random
    warm-up actions sit) is a mild throttle (+0.25) instead of a standstill: TownEnv brakes at 7 m/s² but
    accelerates at 3.5 m/s², so uniform random throttle_brake keeps the car near 0 km/h and never explores
    the goal. min_tb = -1 is the identity.
    """

    def __init__(self, env: gym.Env, min_tb: float = -0.5):
        super().__init__(env)
        if not -1.0 <= min_tb < 1.0:
            raise ValueError(f"min_tb must be in [-1, 1), got {min_tb}")
        self.min_tb = float(min_tb)

    def action(self, action):
        a = np.clip(np.asarray(action, dtype=np.float32), -1.0, 1.0)
        out = a.copy()
        out[1] = self.min_tb + (a[1] + 1.0) * 0.5 * (1.0 - self.min_tb)
        return out
