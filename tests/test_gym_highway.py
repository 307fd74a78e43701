"""highway-env through prefnav's generic adapter (the `highway` extra): names, timing, its reward as weights."""

from __future__ import annotations

import json

import numpy as np
import pytest

highway_env = pytest.importorskip("highway_env")

from prefnav.cli import main  # noqa: E402
from prefnav.gymenv.features import probe_feature_names  # noqa: E402
from prefnav.gymenv.highway import FACTORY, default_weights, make_highway  # noqa: E402
from prefnav.named_weights import HIGHWAY_CONFIG_WEIGHTS, HIGHWAY_FEATURES, PRESETS  # noqa: E402
from prefnav.rl.envs import EnvConfig, EnvSpec, make_env  # noqa: E402

SMALL = {"vehicles_count": 5, "duration": 10}


def test_highway_names_its_terms_and_its_step_time():
    env = make_highway(SMALL)
    assert probe_feature_names(env) == HIGHWAY_FEATURES
    assert env.get_wrapper_attr("dt_s") == 1.0  # highway-fast-v0: one decision per second
    config = highway_env.envs.HighwayEnvFast.default_config()
    assert {k: config[k] for k in HIGHWAY_CONFIG_WEIGHTS} == HIGHWAY_CONFIG_WEIGHTS  # the preset's source
    assert default_weights(env) == pytest.approx(dict(zip(HIGHWAY_FEATURES, PRESETS["highway"].values, strict=True)))


def test_the_highway_preset_is_highway_envs_own_reward_step_by_step():
    spec = EnvSpec(EnvConfig(kind="gym", factory=FACTORY, env_kwargs={"config": SMALL}),
                   w_raw=PRESETS["highway"].values, feature_names=HIGHWAY_FEATURES)
    env = make_env(spec, monitor=False)
    rng = np.random.default_rng(0)
    env.reset(seed=0)
    steps, crashes = 0, 0
    while steps < 40:
        _, r, term, trunc, info = env.step(int(rng.integers(5)))
        steps += 1
        assert info["rewards"]["on_road_reward"] == 1.0
        assert r == pytest.approx(info["env_reward"], abs=1e-12)
        if term or trunc:
            crashes += info["outcome"] == "collision"
            env.reset(seed=steps)
    assert crashes >= 1  # the crash term was in play


def test_highway_cli_generate_and_train_smoke(tmp_path):
    kwargs = json.dumps({"config": SMALL})
    assert main(["generate", "--env", FACTORY, "--env-kwargs", kwargs, "--n", "3", "--policy", "random:1,8,1,1,1",
                 "--out", str(tmp_path / "q")]) == 0
    assert main(["train", "--env", FACTORY, "--env-kwargs", kwargs, "--weights", "highway", "--preset", "smoke",
                 "--steps", "60", "--out", str(tmp_path / "r")]) == 0
    record = json.loads((tmp_path / "r" / "config.json").read_text())
    assert record["train"]["agent"]["algo"] == "dqn" and record["feature_names"] == list(HIGHWAY_FEATURES)
    rows = [json.loads(line) for line in (tmp_path / "r" / "eval.jsonl").read_text().splitlines()]
    assert rows and all(r["mean_reward"] == pytest.approx(r["mean_env_return"]) for r in rows)
