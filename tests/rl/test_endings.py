"""Where evaluation episodes end (rl.evaluate.describe_ending / summarize_endings), on real episodes of the embedded
towns: drives stopped on purpose inside a junction, mid lane change and at the start, and one that reaches its goal."""

import gymnasium as gym
import numpy as np

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.policies.modular import DriverParams, ModularDriver, lane_change_spans, lane_change_steps, route_edges
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env
from prefnav.rl.evaluate import endings_table, evaluate_model, route_path, run_episodes, summarize_endings

TOWN = {"blocks": (2, 2), "camera": False, "max_steps": 400}
TOWN10HD_FACTORY = "prefnav.rl.envs:make_town10hd"


class Pair(gym.Wrapper):
    """Every reset starts from `start` toward `goal`, then tells the driver."""

    def __init__(self, env, start: int, goal: int, driver):
        super().__init__(env)
        self.pair, self.driver = {"start": int(start), "goal": int(goal)}, driver

    def reset(self, *, seed=None, options=None):
        out = self.env.reset(seed=seed, options=self.pair)
        self.driver.reset(self.env.unwrapped)
        return out


class StopWhen:
    """A stand-in policy: the modular driver at `speed_kmh` until `stop(env)` holds, then full brake for good."""

    def __init__(self, stop, speed_kmh: float = 15.0):
        self.stop, self.speed_kmh = stop, speed_kmh

    def reset(self, base):
        self.base, self.stopped = base, False
        self.driver = ModularDriver(np.random.default_rng(0), DriverParams(target_speed_kmh=self.speed_kmh))
        self.driver.reset(base)

    def predict(self, obs, deterministic=True):
        self.stopped = self.stopped or self.stop(self.base)
        action = np.array([0.0, -1.0]) if self.stopped else self.driver.act(obs, self.base)
        return np.asarray(action, dtype=np.float32), None


def _env(town, factory=None):
    config = EnvConfig(town=town) if factory is None else EnvConfig(town=town, factory=factory)
    return make_env(EnvSpec(config, w_raw=tuple(PAPER_LEARNED_WEIGHTS)))


def _crossing_pair(town, crossings):
    """The (start, goal) of the shortest route that passes within 3 m of a crossing node, 25 m or more after the start
    and before the goal."""
    best, pair = np.inf, None
    for i in range(town.n_spawn):
        for j in range(town.n_spawn):
            path = route_path(town, i, j) if i != j else None
            if path is None:
                continue
            cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
            near = np.linalg.norm(path[:, None] - crossings[None], axis=2).min(axis=1) < 3.0
            if near.any() and 25.0 <= cum[np.argmax(near)] <= cum[-1] - 25.0 and cum[-1] < best:
                best, pair = cum[-1], (i, j)
    assert pair is not None, "no route crosses a junction"
    return pair


def test_endings_in_a_junction_at_the_start_and_at_the_goal():
    env = _env(TOWN)
    town = env.unwrapped.town
    degree = np.bincount(town.edges.ravel(), minlength=len(town.node_xy))
    crossings = town.node_xy[degree >= 3]
    start, goal = _crossing_pair(town, crossings)

    def near_crossing(base):
        x, y, _, _ = base.car_state
        return np.linalg.norm(crossings - [x, y], axis=1).min() < 5.0

    stop_in_junction = StopWhen(near_crossing)
    ep = run_episodes(stop_in_junction, Pair(env, start, goal, stop_in_junction), 1, seed=0)[0]
    end = ep["ending"]
    assert ep["outcome"] == "timeout" and end["road_kind"] == "junction", end
    gx, gy = town.spawn[goal, :2]
    assert np.isclose(end["dist_to_goal_m"], np.hypot(gx - end["pos_m"][0], gy - end["pos_m"][1]))
    assert 0.05 < end["route_progress"] < 0.95 and end["off_route_m"] < 1.5 and end["route_m"] > 50
    assert end["driven_m"] > 20

    at_once = StopWhen(lambda base: True)
    ep0 = run_episodes(at_once, Pair(env, start, goal, at_once), 1, seed=0)[0]
    assert ep0["outcome"] == "timeout" and ep0["ending"]["road_kind"] != "junction"
    assert ep0["ending"]["route_progress"] < 0.01 and ep0["ending"]["driven_m"] < 0.01
    straight_m = np.hypot(*(town.spawn[goal, :2] - town.spawn[start, :2]))
    assert np.isclose(ep0["ending"]["start_dist_to_goal_m"], straight_m)
    assert not ep0["ending"]["wrong_way"] and not end["wrong_way"]
    assert abs(ep0["ending"]["goal_progress"]) < 1e-6 and 0.05 < ep["ending"]["goal_progress"] < 0.95

    never = StopWhen(lambda base: False, speed_kmh=35.0)
    result = evaluate_model(never, Pair(env, start, goal, never), 1, seed=0)
    end = result["episodes"][0]["ending"]
    assert result["success_rate"] == 1.0 and end["route_progress"] > 0.97
    assert end["dist_to_goal_m"] < town.spec.lane_width_m
    assert result["endings"]["success"]["n"] == 1

    table = summarize_endings([ep, ep0, result["episodes"][0]])
    assert list(table) == ["success", "timeout"]
    assert table["timeout"]["n"] == 2 and table["timeout"]["share"] == 2 / 3 and table["timeout"]["wrong_way"] == 0
    assert sum(table["timeout"]["road_kinds"].values()) == 2 and table["timeout"]["road_kinds"]["junction"] == 1
    lines = endings_table(table)
    assert lines[0].split()[0] == "ending" and lines[2].split()[:2] == ["timeout", "2"]
    env.close()


def _lane_change_pair(town):
    """A (start, goal, from edge, ChangeSpan) whose route changes lanes once, on the start's own lane."""
    for (a, b), (_, w1) in zip(town.lane_change_edges, town.lane_change_window_m, strict=True):
        starts = [i for i in range(town.n_spawn) if town.spawn_edge[i] == a and town.spawn_s_m[i] < w1 - 45]
        goals = [j for j in range(town.n_spawn) if town.spawn_edge[j] == b]
        for i in starts:
            for j in goals:
                seq = route_edges(town, i, j) if town.spawn_s_m[j] >= town.spawn_s_m[i] + 50 else None
                if seq and lane_change_steps(town, seq) == [0]:
                    return i, j, int(a), lane_change_spans(town, i, seq, j)[0]
    raise AssertionError("no route changes lanes on its start lane")


def test_town10hd_ending_mid_lane_change():
    env = _env({"camera": False, "max_steps": 600}, TOWN10HD_FACTORY)
    town = env.unwrapped.town
    found = _lane_change_pair(town)
    start, goal, edge, span = found
    poly = town.edge_polylines[edge]
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(poly, axis=0), axis=1))])
    mid_m = (span.begin_m + span.end_m) / 2

    def mid_change(base):
        x, y, _, _ = base.car_state
        k = int(np.argmin(np.linalg.norm(poly - [x, y], axis=1)))
        return cum[k] >= mid_m

    policy = StopWhen(mid_change, speed_kmh=10.0)
    ep = run_episodes(policy, Pair(env, start, goal, policy), 1, seed=0)[0]
    assert ep["outcome"] == "timeout" and ep["ending"]["road_kind"] == "lane_change", ep["ending"]
    assert ep["ending"]["change_allowed"] and ep["ending"]["off_route_m"] < 1.0
    env.close()
