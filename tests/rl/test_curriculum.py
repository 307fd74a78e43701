"""rl.curriculum: the advance rule, the stage wrapper's draws and radius, the schedule's checks."""

import numpy as np
import pytest

from prefnav.rl.curriculum import (
    CurriculumConfig,
    CurriculumPairs,
    CurriculumState,
    Stage,
    advance,
    parse_stages,
    stages_text,
)
from prefnav.sim.env import TownEnv

CFG = CurriculumConfig(stages=(Stage(40.0, 2.0), Stage(80.0, 1.0), Stage(None, 0.5)), advance_at=0.6, window=5)


def test_a_stage_is_left_after_a_window_at_the_rate_and_the_last_is_kept():
    s = CurriculumState()
    for ok in (True, True, False, True):  # 4 < window: not yet, whatever the rate
        s = advance(s, ok, CFG)
    assert s.stage == 0 and s.outcomes == (True, True, False, True)
    s = advance(s, False, CFG)  # 3 of 5 = 0.6: moves on, with no outcomes yet
    assert s == CurriculumState(1, ())
    for ok in (False,) * 7 + (True,) * 2:  # the window slides: old failures drop out
        s = advance(s, ok, CFG)
    assert s.stage == 1 and s.outcomes == (False, False, False, True, True)
    s = advance(advance(s, True, CFG), True, CFG)
    s = advance(s, True, CFG)
    assert s.stage == 2
    for _ in range(20):
        s = advance(s, True, CFG)
    assert s.stage == 2 and len(s.outcomes) == CFG.window


@pytest.mark.parametrize("kw, msg", [
    ({"stages": ()}, "at least one stage"),
    ({"stages": (Stage(80.0, 1.0), Stage(40.0, 1.0))}, "at least as hard"),
    ({"stages": (Stage(40.0, 0.5), Stage(80.0, 1.0))}, "at least as hard"),
    ({"stages": (Stage(None, 0.5), Stage(80.0, 0.5))}, "at least as hard"),
    ({"stages": (Stage(40.0, 1.0),), "advance_at": 0.0}, "advance_at"),
    ({"stages": (Stage(40.0, 1.0),), "window": 0}, "window"),
])
def test_a_schedule_that_gets_easier_or_cannot_advance_is_refused(kw, msg):
    with pytest.raises(ValueError, match=msg):
        CurriculumConfig(**kw)


def test_stages_round_trip_through_text_and_dicts():
    stages = parse_stages("40:2, 70:1,all:0.5")
    assert stages == (Stage(40.0, 2.0), Stage(70.0, 1.0), Stage(None, 0.5))
    assert stages_text(stages) == "40:2,70:1,all:0.5"
    cfg = CurriculumConfig(stages=stages, window=7)
    assert CurriculumConfig.from_dict(cfg.to_dict()) == cfg
    with pytest.raises(ValueError, match="BOUND_M:RADIUS_M"):
        parse_stages("40")
    with pytest.raises(ValueError, match="unknown"):
        CurriculumConfig.from_dict({**cfg.to_dict(), "speed": 1})


def test_the_wrapper_draws_the_stages_pairs_and_sets_its_radius():
    env = CurriculumPairs(TownEnv(blocks=(2, 2), camera=False, max_steps=20), CFG)
    lengths = env._lengths
    seen = set()
    for k in range(30):
        env.reset(seed=k)
        i, j = env.unwrapped.start_index, env.unwrapped.goal_index
        assert lengths[i, j] <= 40.0
        seen.add((i, j))
    assert len(seen) > 5 and env.unwrapped.config.success_radius_m == 2.0
    assert env.reset(seed=1)[1]["start"] == env.reset(seed=1)[1]["start"]  # seeded draws repeat
    env.set_stage(2)  # the whole draw: the env's own, at the final radius
    assert env.unwrapped.config.success_radius_m == 0.5
    far = [lengths[env.reset(seed=k)[1]["start"], env.unwrapped.goal_index] for k in range(40)]
    assert max(far) > 80.0
    with pytest.raises(ValueError, match="stage 3"):
        env.set_stage(3)
    out = env.reset(options={"start": 0, "goal": 5})[1]  # explicit pairs pass through
    assert (out["start"], out["goal"]) == (0, 5)
    assert np.isfinite(lengths).sum() > 0


def test_the_callback_moves_the_training_envs_on_and_resumes_its_state(tmp_path):
    from stable_baselines3 import SAC
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from prefnav.rl.callbacks import CurriculumCallback
    from prefnav.rl.wrappers import StateObservation

    # stage 0's radius covers the whole town: every episode succeeds at once and the stage is left after 3
    cfg = CurriculumConfig(stages=(Stage(40.0, 500.0), Stage(None, 0.5)), advance_at=1.0, window=3)

    def make():
        env = CurriculumPairs(TownEnv(blocks=(2, 2), camera=False, max_steps=20), cfg)
        return Monitor(StateObservation(env, TownEnv.ego_names, None))

    vec = DummyVecEnv([make])
    model = SAC("MlpPolicy", vec, learning_starts=1_000, buffer_size=500, seed=0, device="cpu")
    cb = CurriculumCallback(cfg, out=tmp_path)
    model.learn(60, callback=cb)
    assert cb.state.stage == 1 and [r["stage"] for r in cb.log_rows] == [0, 1]
    assert vec.env_method("set_stage", 1) and vec.envs[0].unwrapped.config.success_radius_m == 0.5
    again = CurriculumCallback(cfg, out=tmp_path)
    again.load_state_dict({**cb.state_dict(), "n_rows": 1})  # a checkpoint taken before the move
    assert again.state.stage == 1 and len((tmp_path / "curriculum.jsonl").read_text().splitlines()) == 1


@pytest.mark.parametrize("algo", ["sac", "drlndt"])
def test_training_with_a_curriculum_and_relabelled_goals_resumes(tmp_path, tiny_config, algo):
    import json

    from prefnav.features import HAND_DESIGNED_WEIGHTS
    from prefnav.rl.relabel import GoalRelabelBuffer, GoalRelabelHistoryBuffer
    from prefnav.rl.run_folder import latest_checkpoint
    from prefnav.rl.train import train
    from prefnav.rl.train_config import TrainConfig, with_overrides

    cur = CurriculumConfig(stages=(Stage(40.0, 500.0), Stage(None, 0.5)), advance_at=1.0, window=2)
    config = with_overrides(tiny_config, agent={"algo": algo, "relabel": 0.5, "steps": 160},
                            env={"curriculum": cur, "town": {**tiny_config.env.town, "success_radius_m": 0.5}})
    assert TrainConfig.from_dict(json.loads(json.dumps(config.to_dict()))).to_dict() == config.to_dict()
    out = tmp_path / algo
    first = train(with_overrides(config, agent={"steps": 80}), HAND_DESIGNED_WEIGHTS, out)
    assert first.num_timesteps == 80 and latest_checkpoint(out) is not None
    rows = [json.loads(line) for line in (out / "curriculum.jsonl").read_text().splitlines()]
    assert [r["stage"] for r in rows] == [0, 1]  # stage 0's episodes all succeed: left after two
    result = train(config, HAND_DESIGNED_WEIGHTS, out, resume=True)
    assert result.resumed_from == 80 and result.num_timesteps == 160
    assert [json.loads(line)["stage"] for line in (out / "curriculum.jsonl").read_text().splitlines()] == [0, 1]
    from stable_baselines3 import SAC

    buffer = SAC.load(out / "final_model.zip", device="cpu").replay_buffer_class
    assert buffer is (GoalRelabelHistoryBuffer if algo == "drlndt" else GoalRelabelBuffer)
