"""Goal relabelling (hindsight) for the drive envs: a replayed step is also shown with a goal the car reached
later in the same episode, its goal inputs, reward and termination recomputed exactly for that goal.

Everything the town's reward says about a goal is computable from the car's poses: the potential feature is the
step's decrease in distance to the goal, success is the step's segment passing within the goal radius, and the
ego vector's goal inputs (distance, direction in the car frame) follow from the pose, and route guidance
(`rl.route_guidance`), where the state has it, follows the car's own driven path to the new goal. The other features
(collision, the speed band, running out of steps or standing still) do not depend on the goal and are kept, except
that a step that reaches the new goal ends there (success comes before timeout and long_time).

`rl.wrappers.PoseInfo` (in every drive env stack) puts the pose before each step into its info;
`GoalRelabelBuffer` (flat states: SAC) and `GoalRelabelHistoryBuffer` (windows of frames: DRLNDT) store the
poses and φ_t beside each transition and relabel a fraction of every batch with a "future" goal (Andrychowicz et
al. 2017), under their own seeded generator. Because they keep φ_t, `reweight` can show a whole buffer under
another reward (a run that continues a policy trained on an earlier reward).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.type_aliases import ReplayBufferSamples

from prefnav.features import FEATURE_NAMES, R_SUCCESS
from prefnav.rl.history_buffer import HistoryReplayBuffer
from prefnav.rl.route_guidance import check_ahead_m, driven_points, guidance_inputs
from prefnav.rl.wrappers import EGO_SCALE
from prefnav.sim.episode import EGO_NAMES


@dataclass(frozen=True)
class GoalLayout:
    """Where a state vector keeps its goal inputs and how the reward is made, to recompute both for a new goal.

    offset: index of the ego vector's first entry in the state (the encoder's latent comes first); w_raw and
    reward_scale: the training reward; dist_high_m: the ego space's clip of the distance; route_ahead_m: the
    distances of the route guidance just before the ego vector (none: the state has no guidance)."""

    offset: int
    w_raw: tuple[float, ...]
    reward_scale: float
    success_radius_m: float
    dist_high_m: float = math.inf
    feature_names: tuple[str, ...] = FEATURE_NAMES
    route_ahead_m: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "route_ahead_m", check_ahead_m(self.route_ahead_m))
        if 2 * len(self.route_ahead_m) > self.offset:
            raise ValueError(f"{len(self.route_ahead_m)} route guidance points need {2 * len(self.route_ahead_m)} "
                             f"state entries before the ego vector at {self.offset}")
        if len(self.w_raw) != len(self.feature_names):
            raise ValueError(f"{len(self.w_raw)} weights for the features {list(self.feature_names)}")
        for name in ("success", "potential"):
            if name not in self.feature_names:
                raise ValueError(f"goal relabelling recomputes the {name} feature; these features have none")
        if not self.success_radius_m > 0 or self.offset < 0:
            raise ValueError(f"need success_radius_m > 0 and offset >= 0, got {self.success_radius_m}, {self.offset}")

    @property
    def columns(self) -> tuple[int, int, int]:
        """State indices of dist_to_goal_m, goal_cos, goal_sin."""
        return tuple(self.offset + EGO_NAMES.index(n) for n in ("dist_to_goal_m", "goal_cos", "goal_sin"))

    @property
    def route_columns(self) -> list[int]:
        """State indices of the route guidance (empty without it)."""
        return list(range(self.offset - 2 * len(self.route_ahead_m), self.offset))


def goal_inputs(poses: np.ndarray, goals: np.ndarray, layout: GoalLayout) -> np.ndarray:
    """(..., 3) goal inputs [dist / scale, cos, sin] of cars at poses (..., 3: x, y, yaw) for goals (..., 2), as
    ego_vector and StateObservation compute them."""
    dx, dy = goals[..., 0] - poses[..., 0], goals[..., 1] - poses[..., 1]
    d = np.hypot(dx, dy)
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    far = d > 1e-9
    safe = np.where(far, d, 1.0)
    gc = np.where(far, (dx * c + dy * s) / safe, 1.0)
    gs = np.where(far, (-dx * s + dy * c) / safe, 0.0)
    dist = np.minimum(d, layout.dist_high_m) / EGO_SCALE["dist_to_goal_m"]
    return np.stack([dist, np.clip(gc, -1.0, 1.0), np.clip(gs, -1.0, 1.0)], axis=-1).astype(np.float32)


def relabelled_reward(phi: np.ndarray, before: np.ndarray, after: np.ndarray, goals: np.ndarray,
                      layout: GoalLayout) -> tuple[np.ndarray, np.ndarray]:
    """(reward (B,), terminated (B,)) of steps from poses `before` to `after` (B, ≥2) with φ_t `phi` (B, d), had the
    goal been `goals` (B, 2)."""
    names = layout.feature_names
    js, jp = names.index("success"), names.index("potential")
    jc = names.index("collision") if "collision" in names else -1
    collided = phi[:, jc] != 0 if jc >= 0 else np.zeros(len(phi), dtype=bool)
    a, b = before[:, :2], after[:, :2]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", goals - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0.0, 1.0)
    closest = np.hypot(*(a + t[:, None] * ab - goals).T)
    success = ~collided & (closest < layout.success_radius_m)
    out = np.array(phi, dtype=np.float64, copy=True)
    out[:, js] = R_SUCCESS * success
    out[:, jp] = np.hypot(*(goals - a).T) - np.hypot(*(goals - b).T)
    for name in ("timeout", "long_time"):  # a step that reaches the goal ends with success, not these
        if name in names:
            out[success, names.index(name)] = 0.0
    reward = layout.reward_scale * (out @ np.asarray(layout.w_raw, dtype=np.float64))
    return reward.astype(np.float32), collided | success


class _Relabel:
    """The bookkeeping both buffers share: per transition the poses before and after, φ_t, and where its episode
    ends; `_future_goals` draws, for each sampled transition, the position after a later step of its episode."""

    def _init_relabel(self, layout: GoalLayout, fraction: float, seed: int) -> None:
        if not 0 <= fraction <= 1:
            raise ValueError(f"relabel fraction must be in [0, 1], got {fraction}")
        shape = (self.buffer_size, self.n_envs)
        self.layout, self.fraction = layout, float(fraction)
        self.pose_before = np.zeros((*shape, 3), dtype=np.float64)
        self.pose_after = np.zeros((*shape, 3), dtype=np.float64)
        self.phi = np.zeros((*shape, len(layout.feature_names)), dtype=np.float64)
        self.ep_t = np.zeros(shape, dtype=np.int64)  # the step's index in its episode
        self.ep_len = np.full(shape, -1, dtype=np.int64)  # its episode's length once it ended, else -1
        self.arc_after = np.zeros(shape, dtype=np.float64)  # the arc length driven in its episode after the step
        self._t = np.zeros(self.n_envs, dtype=np.int64)
        self._arc = np.zeros(self.n_envs, dtype=np.float64)
        self._begin = np.zeros(self.n_envs, dtype=np.int64)
        if not hasattr(self, "rng"):
            self.rng = np.random.default_rng(seed)

    def reweight(self, w_raw, reward_scale: float) -> None:
        """Recompute every stored reward for another reward `reward_scale · w_raw·φ` (its φ_t are kept), and end
        the episodes still open: a run that continues from this buffer (rl.train's warm start) begins with a fresh
        reset, so no stored step's episode goes on."""
        layout = replace(self.layout, w_raw=tuple(float(v) for v in w_raw), reward_scale=float(reward_scale))
        upper = self.buffer_size if self.full else self.pos
        self.layout = layout
        w = np.asarray(layout.w_raw, dtype=np.float64)
        self.rewards[:upper] = (layout.reward_scale * (self.phi[:upper] @ w)).astype(self.rewards.dtype)
        for k in range(self.n_envs):
            if self._t[k]:
                idx = (self._begin[k] + np.arange(self._t[k])) % self.buffer_size
                self.ep_len[idx, k] = self._t[k]
                self._t[k] = 0

    def _record(self, done: np.ndarray, infos: list[dict[str, Any]]) -> None:
        """Store the extras of the transitions about to be written at self.pos (call before the parent's add)."""
        i = self.pos
        if not hasattr(self, "arc_after"):  # a buffer saved before arc lengths were kept (its runs had no guidance)
            self.arc_after = np.zeros(self.ep_t.shape, dtype=np.float64)
            self._arc = np.zeros(self.n_envs, dtype=np.float64)
        for k, info in enumerate(infos):
            self.pose_before[i, k] = info["pose_before"]
            self.pose_after[i, k] = (*info["pos_m"], info["yaw_rad"])
            self.phi[i, k] = info["phi"]
            if self._t[k] == 0:
                self._begin[k] = i
                self._arc[k] = 0.0
            self._arc[k] += float(np.hypot(*(self.pose_after[i, k, :2] - self.pose_before[i, k, :2])))
            self.arc_after[i, k] = self._arc[k]
            self.ep_t[i, k] = self._t[k]
            self.ep_len[i, k] = -1
            self._t[k] += 1
            if done[k]:
                idx = (self._begin[k] + np.arange(self._t[k])) % self.buffer_size
                self.ep_len[idx, k] = self._t[k]
                self._t[k] = 0

    def _future_goals(self, inds: np.ndarray, envs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(goals (B, 2), steps ahead (B,)): the position after a step drawn uniformly from [this step, the last
        stored step of its episode], and how many steps after this one that step is."""
        t = self.ep_t[inds, envs]
        length = self.ep_len[inds, envs]
        ongoing = length < 0
        length = np.where(ongoing, self._t[envs], length)  # an ongoing episode: the steps stored so far
        ahead = np.maximum(length - 1 - t, 0)
        u = np.floor(self.rng.random(len(inds)) * (ahead + 1)).astype(np.int64)
        return self.pose_after[(inds + u) % self.buffer_size, envs, :2], u

    def _route_guidance(self, steps: np.ndarray, envs: np.ndarray, span: np.ndarray, after: bool) -> np.ndarray:
        """(..., 2K) guidance toward a relabelled goal along the driven path, for frames at the poses before (or,
        `after`, after) the steps `steps` (...), the goal being the position after step steps + span."""
        flat_i, flat_e, flat_span = steps.reshape(-1), np.broadcast_to(envs, steps.shape).reshape(-1), span.reshape(-1)
        pos_b, pos_a = self.pose_before[:, :, :2], self.pose_after[:, :, :2]
        arc = self.arc_after[flat_i, flat_e]
        poses = (self.pose_after if after else self.pose_before)[flat_i, flat_e]
        if not after:
            arc = arc - np.hypot(*(pos_a[flat_i, flat_e] - pos_b[flat_i, flat_e]).T)
        ahead = self.layout.route_ahead_m
        points = np.empty((len(flat_i), len(ahead), 2))
        for k in np.unique(flat_e):  # the path of each env's column of the ring
            m = flat_e == k
            points[m] = driven_points(pos_b[:, k], pos_a[:, k], self.arc_after[:, k], flat_i[m], flat_span[m], arc[m],
                                      ahead)
        return guidance_inputs(poses, points, ahead).reshape(*steps.shape, 2 * len(ahead))

    def _relabel_rewards(self, inds: np.ndarray, envs: np.ndarray, goals: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
        """(reward, done) columns (B, 1) of the transitions for the new goals."""
        r, term = relabelled_reward(self.phi[inds, envs], self.pose_before[inds, envs], self.pose_after[inds, envs],
                                    goals, self.layout)
        return r.reshape(-1, 1), term.astype(np.float32).reshape(-1, 1)

    def _split(self, n: int) -> np.ndarray:
        """Which of n sampled transitions to relabel."""
        return self.rng.random(n) < self.fraction

    def _get_samples(self, batch_inds: np.ndarray, env=None) -> ReplayBufferSamples:
        """A batch as the parent buffer builds it, `fraction` of it shown with future goals."""
        envs = self.rng.integers(0, self.n_envs, size=len(batch_inds))
        obs, nxt = self._states(batch_inds, envs)
        done = (self.dones[batch_inds, envs] * (1 - self.timeouts[batch_inds, envs])).reshape(-1, 1)
        reward = self.rewards[batch_inds, envs].reshape(-1, 1).copy()
        pick = self._split(len(batch_inds))
        if pick.any():
            i, e = batch_inds[pick], envs[pick]
            goals, ahead = self._future_goals(i, e)
            obs[pick], nxt[pick] = self._relabel_states(obs[pick], nxt[pick], i, e, goals, ahead)
            reward[pick], done[pick] = self._relabel_rewards(i, e, goals)
        data = (self._normalize_obs(obs, env), self.actions[batch_inds, envs, :], self._normalize_obs(nxt, env),
                done, self._normalize_reward(reward, env))
        return ReplayBufferSamples(*tuple(map(self.to_torch, data)))


class GoalRelabelBuffer(_Relabel, ReplayBuffer):
    """SB3 ReplayBuffer over flat states [latent, ego] that relabels `fraction` of each batch with future goals."""

    def __init__(self, buffer_size: int, observation_space: spaces.Box, action_space: spaces.Space,
                 device: Any = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, *, layout: GoalLayout, fraction: float = 0.5,
                 seed: int = 0):
        if optimize_memory_usage:
            raise ValueError("goal relabelling needs the next observations: optimize_memory_usage must be off")
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         handle_timeout_termination=handle_timeout_termination)
        self._init_relabel(layout, fraction, seed)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        self._record(np.asarray(done), infos)
        super().add(obs, next_obs, action, reward, done, infos)

    def sample(self, batch_size: int, env=None) -> ReplayBufferSamples:
        upper = self.buffer_size if self.full else self.pos
        return self._get_samples(self.rng.integers(0, upper, size=batch_size), env=env)

    def _states(self, batch_inds: np.ndarray, envs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return (self.observations[batch_inds, envs].astype(np.float32, copy=True),
                self.next_observations[batch_inds, envs].astype(np.float32, copy=True))

    def _relabel_states(self, obs, nxt, i, e, goals, ahead) -> tuple[np.ndarray, np.ndarray]:
        """The states' goal inputs (and route guidance) for the new goals, from the poses before and after each
        step."""
        cols = list(self.layout.columns)
        obs[:, cols] = goal_inputs(self.pose_before[i, e], goals, self.layout)
        nxt[:, cols] = goal_inputs(self.pose_after[i, e], goals, self.layout)
        if self.layout.route_ahead_m:
            route = self.layout.route_columns
            obs[:, route] = self._route_guidance(i, e, ahead, after=False)
            nxt[:, route] = self._route_guidance(i, e, ahead, after=True)
        return obs, nxt


class GoalRelabelHistoryBuffer(_Relabel, HistoryReplayBuffer):
    """HistoryReplayBuffer (DRLNDT windows) that relabels `fraction` of each batch: every frame of both windows
    gets the new goal's inputs for its own pose."""

    def __init__(self, buffer_size: int, observation_space: spaces.Box, action_space: spaces.Space,
                 device: Any = "auto", n_envs: int = 1, optimize_memory_usage: bool = False,
                 handle_timeout_termination: bool = True, seed: int = 0, *, layout: GoalLayout,
                 fraction: float = 0.5):
        super().__init__(buffer_size, observation_space, action_space, device=device, n_envs=n_envs,
                         optimize_memory_usage=optimize_memory_usage,
                         handle_timeout_termination=handle_timeout_termination, seed=seed)
        self._init_relabel(layout, fraction, seed)

    def add(self, obs, next_obs, action, reward, done, infos) -> None:
        self._record(np.asarray(done), infos)
        super().add(obs, next_obs, action, reward, done, infos)

    def _states(self, batch_inds: np.ndarray, envs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.windows(batch_inds, envs)

    def _relabel_states(self, obs, nxt, i, e, goals, ahead) -> tuple[np.ndarray, np.ndarray]:
        """Every real frame of both windows gets the new goals' inputs (and route guidance) for the pose of its own
        step."""
        n = self.history_len
        back = np.arange(n - 1, -1, -1)
        frame_idx = (i[:, None] - back[None, :]) % self.buffer_size  # the steps whose frames the window holds
        poses = self.pose_before[frame_idx, e[:, None]]  # obs frame of step t: the pose before step t
        next_poses = np.concatenate([poses[:, 1:], self.pose_after[i, e][:, None]], axis=1)
        cols = list(self.layout.columns)
        g = np.broadcast_to(goals[:, None, :], (len(i), n, 2))
        obs[..., cols] = np.where(obs[..., -1:] > 0, goal_inputs(poses, g, self.layout), obs[..., cols])
        nxt[..., cols] = np.where(nxt[..., -1:] > 0, goal_inputs(next_poses, g, self.layout), nxt[..., cols])
        if self.layout.route_ahead_m:  # frame j of obs is the pose before step i - back[j]; of nxt, one step later
            route = self.layout.route_columns
            span = back[None, :] + ahead[:, None]
            obs_g = self._route_guidance(frame_idx, e[:, None], span, after=False)
            nxt_g = np.concatenate([obs_g[:, 1:], self._route_guidance(i[:, None], e[:, None], ahead[:, None],
                                                                       after=True)], axis=1)
            obs[..., route] = np.where(obs[..., -1:] > 0, obs_g, obs[..., route])
            nxt[..., route] = np.where(nxt[..., -1:] > 0, nxt_g, nxt[..., route])
        return obs, nxt
