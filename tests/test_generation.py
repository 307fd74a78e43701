"""generate_set: the kind mix, per-step records, Φ = Σφ, determinism, I/O and re-simulation."""

import numpy as np
import pytest

from prefnav.features import trajectory_features
from prefnav.generation import STATE_NAMES, GenerationConfig, generate_set, plan_kinds, summary_rows
from prefnav.policies import RANDOM_KINDS, SPECIAL_KINDS
from prefnav.sim.env import TownEnv
from prefnav.trajectory import TrajectorySet


@pytest.fixture(scope="module")
def small_set():
    return generate_set(GenerationConfig(n=12, town={"max_steps": 200}), seed=5)


def test_plan_kinds_default_mix():
    kinds = plan_kinds(50, 0.2, 0.05)
    assert kinds.count("modular") == 10
    n_special = sum(k in SPECIAL_KINDS for k in kinds)
    assert n_special == round(50 * 0.05)
    assert sum(k in RANDOM_KINDS for k in kinds) == 50 - 10 - n_special
    assert set(RANDOM_KINDS) <= set(kinds)


def test_records_are_consistent(small_set):
    ts = small_set
    assert ts.n == 12 and len(ts.kinds) == 12 and len(ts.outcomes) == 12
    assert ts.states.shape == (ts.offsets[-1], len(STATE_NAMES)) and ts.meta["state_names"] == list(STATE_NAMES)
    assert ts.actions.shape == (ts.offsets[-1], 2)
    for i in range(ts.n):
        assert np.allclose(ts.phi[i], trajectory_features(ts.step_phi[ts.steps(i)]))
        assert ts.outcomes[i] in {"success", "collision", "long_time", "timeout"}
        assert ts.length(i) <= 200
    assert len(ts.meta["start"]) == len(ts.meta["goal"]) == 12


def test_deterministic_and_seed_dependent(small_set):
    again = generate_set(GenerationConfig(n=12, town={"max_steps": 200}), seed=5)
    other = generate_set(GenerationConfig(n=12, town={"max_steps": 200}), seed=6)
    assert np.array_equal(small_set.phi, again.phi) and small_set.meta["start"] == again.meta["start"]
    assert not np.array_equal(small_set.phi, other.phi)


def test_save_load_and_resimulate(small_set, tmp_path):
    ts = TrajectorySet.load(small_set.save(tmp_path / "t.npz"))
    assert np.array_equal(ts.phi, small_set.phi) and ts.meta == small_set.meta
    i = int(np.argmax([ts.length(k) for k in range(ts.n)]))
    env = TownEnv(ts.meta["town_config"])
    env.reset(options={"start": ts.meta["start"][i], "goal": ts.meta["goal"][i]})
    for a, st in zip(ts.actions[ts.steps(i)], ts.states[ts.steps(i)], strict=True):
        _, _, _, _, info = env.step(a)
        assert np.allclose(info["pos_m"], st[:2], atol=1e-3)
    assert info["outcome"] == ts.outcomes[i]


def test_summary_rows(small_set):
    rows = summary_rows(small_set)
    assert sum(r["n"] for r in rows) == 12
    for r in rows:
        assert r["success"] + r["collision"] + r["long_time"] + r["timeout"] == r["n"]


def test_config_validation():
    with pytest.raises(ValueError):
        GenerationConfig(n=1)
    with pytest.raises(ValueError):
        GenerationConfig(modular_frac=0.9, special_frac=0.2)
    with pytest.raises(ValueError):
        generate_set(GenerationConfig(n=3, town={"bogus": 1}))


def test_sim_must_be_known():
    with pytest.raises(ValueError, match="sim"):
        GenerationConfig(sim="metadrive")


def test_designed_protocol_groups_share_start_and_goal():
    from prefnav.generation import plan_episodes
    from prefnav.policies.designed import DESIGNED_KINDS

    cfg = GenerationConfig(n=20, protocol="designed", town={"max_steps": 300})
    plan = plan_episodes(cfg)
    assert [k for k, g in plan[:12]] == list(DESIGNED_KINDS) * 2 and [g for _, g in plan[:12]] == [0] * 6 + [1] * 6
    assert all(g == -1 for _, g in plan[12:]) and "modular" in [k for k, _ in plan[12:]]
    ts = generate_set(cfg, seed=3)
    groups = ts.meta["group"]
    for g in (0, 1):
        idx = [i for i in range(ts.n) if groups[i] == g]
        assert len({ts.meta["start"][i] for i in idx}) == 1 and len({ts.meta["goal"][i] for i in idx}) == 1
        by_kind = {ts.kinds[i]: ts.outcomes[i] for i in idx}
        assert by_kind["designed_arrive"] == "success" and by_kind["designed_crash"] == "collision"
        assert by_kind["designed_stop_short"] == "timeout" and by_kind["designed_out_of_time"] == "long_time"
    assert ts.meta["generation"]["protocol"] == "designed"


def test_paper_protocol_is_the_paper_mix():
    from prefnav.generation import plan_episodes

    plan = plan_episodes(GenerationConfig(n=50, protocol="paper"))
    assert [k for k, _ in plan] == plan_kinds(50, 0.2, 0.05) and all(g == -1 for _, g in plan)
    with pytest.raises(ValueError):
        GenerationConfig(protocol="clever")
    with pytest.raises(ValueError):
        GenerationConfig(designed_route_m=(50.0, 10.0))


def test_summary_rows_of_another_env_count_its_own_endings():
    from prefnav.gymenv.rollout import GymGenerationConfig, generate_gym_set

    ts = generate_gym_set(GymGenerationConfig(env="corridor_env:make_corridor", n=6, policies=("random:0,0,1",),
                                              env_kwargs={"max_steps": 5}), seed=0)
    (row,) = summary_rows(ts)
    outcomes = {k for k in row if k not in ("kind", "n", "success_rate", "mean_length") and not k.startswith("mean_")}
    assert outcomes == set(ts.outcomes) and sum(row[o] for o in outcomes) == 6
    assert "long_time" not in row and "mean_progress" in row
