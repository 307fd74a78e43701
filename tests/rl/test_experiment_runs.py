import json
from dataclasses import replace

import pytest

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.experiment import POLICIES, run_dir, run_experiment
from prefnav.rl.presets import PRESETS, Preset, get_preset


def test_presets_are_valid_and_frozen():
    assert set(PRESETS) == {"smoke", "cpu", "cpu-town", "cpu-town10hd", "paper"}
    town = get_preset("cpu-town")  # the paper's task: the whole draw at 0.5 m, reached through the curriculum
    assert town.train.env.max_route_m is None and town.town["success_radius_m"] == 0.5
    final = town.train.env.curriculum.final
    assert final.max_route_m is None and final.success_radius_m == 0.5
    paper = get_preset("paper")
    t = paper.train.agent.transformer
    assert (t.history_len, t.n_heads, t.head_dim, t.mlp_dim) == (50, 6, 64, 512)
    assert paper.vae.latent_dim == 256 and paper.vae.n_frames == 65_536 and paper.train.agent.steps == 50_000_000
    with pytest.raises(ValueError, match="unknown preset"):
        get_preset("huge")
    with pytest.raises(ValueError, match="videos"):
        Preset(name="x", train=paper.train, final_eval_episodes=1, videos=2)
    with pytest.raises(AttributeError):
        paper.name = "y"


def test_smoke_experiment_resumes_and_writes_tables(tmp_path):
    smoke = get_preset("smoke")
    preset = replace(smoke, vae=None, videos=0, town={**smoke.town, "success_radius_m": 2.0})
    out = tmp_path / "exp"
    tables = run_experiment(preset, PAPER_LEARNED_WEIGHTS, "paper", [0], out)
    assert [r["policy"] for r in tables["table4"]] == [p.label for p in POLICIES]
    # a preset with its own goal radius is also judged by the paper's 0.5 m
    ev = json.loads((run_dir(out, POLICIES[0], 0) / "eval_final.json").read_text())
    assert ev["paper_radius"]["success_radius_m"] == 0.5 and 0 <= ev["paper_radius"]["success_rate"] <= 1
    assert "success_rate_r0.5m" in tables["table4"][0]
    chosen = json.loads((run_dir(out, POLICIES[0], 0) / "selection.json").read_text())
    assert ev["model_chosen_on"] == f"validation: 1 episodes from seed 20000, {chosen['chosen']}, step {chosen['step']}"
    for name in ("table3_training.csv", "table3_training.md", "table4_evaluation.csv", "table4_endings.md", "fig8.png"):
        assert (out / name).is_file()
    hand = json.loads((run_dir(out, POLICIES[1], 0) / "config.json").read_text())
    assert hand["weights_source"] == "hand"
    # the reference: the modular driver on the evaluation's own draws, beside the tables
    [ref] = tables["modular"]
    assert ref == json.loads((out / "modular_reference.json").read_text())
    assert ref["episodes"] == preset.final_eval_episodes == sum(ref["outcomes"].values())
    assert ref["success_rate"] == ref["outcomes"].get("success", 0) / ref["episodes"]
    assert f"success {ref['success_rate']:.2f}" in (out / "table4_evaluation.md").read_text()
    # a rerun skips finished runs: their results stay byte for byte
    before = (run_dir(out, POLICIES[0], 0) / "final.json").read_bytes()
    (run_dir(out, POLICIES[3], 0) / "final.json").unlink()  # as if cut off after its last checkpoint
    (run_dir(out, POLICIES[3], 0) / "eval_final.json").unlink()
    run_experiment(preset, PAPER_LEARNED_WEIGHTS, "paper", [0], out)
    assert (run_dir(out, POLICIES[0], 0) / "final.json").read_bytes() == before
    resumed = json.loads((run_dir(out, POLICIES[3], 0) / "final.json").read_text())
    assert resumed["resumed_from"] == preset.train.agent.steps


def test_table4_reports_unbounded_success_when_present(tmp_path):
    import json

    from prefnav.rl.experiment import POLICIES, run_dir, write_tables

    for policy in POLICIES:
        for seed, sr in ((0, 0.5), (1, 1.0)):
            folder = run_dir(tmp_path, policy, seed)
            folder.mkdir(parents=True)
            final = {"mean_length": 10.0, "mean_reward": 1.0, "success_rate": sr}
            (folder / "final.json").write_text(json.dumps({"final": final}))
            (folder / "eval_final.json").write_text(json.dumps({**final, "response_time": 1e-3,
                                                               "unbounded": {**final, "success_rate": sr / 2}}))
    tables = write_tables(tmp_path, [0, 1])
    row = tables["table4"][0]
    assert row["success_rate"] == 0.75 and row["success_rate_unbounded"] == 0.375
    assert "success_rate_unbounded" in (tmp_path / "table4_evaluation.md").read_text()


def test_hand_weight_policies_can_run_on_fewer_seeds(tmp_path):
    import json

    import pytest

    from prefnav.rl.experiment import POLICIES, policy_seeds, run_dir, write_tables

    by_policy = policy_seeds(POLICIES, [0, 1, 2], hand_seeds=[0])
    assert by_policy == {"drlndt_aprl": (0, 1, 2), "drlndt_hand": (0,), "sac_aprl": (0, 1, 2), "sac_hand": (0,)}
    with pytest.raises(ValueError, match="subset"):
        policy_seeds(POLICIES, [0, 1], hand_seeds=[3])
    for policy in POLICIES:
        for seed in by_policy[policy.key]:  # a hand-weight run on seed 1 or 2 does not exist, and is not read
            folder = run_dir(tmp_path, policy, seed)
            folder.mkdir(parents=True)
            final = {"mean_length": 10.0, "mean_reward": 1.0, "success_rate": seed / 2}
            (folder / "final.json").write_text(json.dumps({"final": final}))
            (folder / "eval_final.json").write_text(json.dumps({**final, "response_time": 1e-3}))
    rows = {r["policy"]: r for r in write_tables(tmp_path, by_policy)["table4"]}
    assert rows["SAC + APRL"]["seeds"] == 3 and rows["SAC + APRL"]["success_rate"] == 0.5
    assert rows["SAC (hand weights)"]["seeds"] == 1 and rows["SAC (hand weights)"]["success_rate"] == 0.0
    assert "SAC (hand weights): 1" in (tmp_path / "table4_evaluation.md").read_text()


def test_table4_reports_collisions_the_worst_seed_and_where_episodes_ended(tmp_path):
    import csv
    import json

    from prefnav.rl.experiment import POLICIES, run_dir, write_tables

    def episode(outcome, kind, dist_m):
        return {"outcome": outcome, "success": outcome == "success", "collision": outcome == "collision",
                "ending": {"road_kind": kind, "dist_to_goal_m": dist_m, "route_progress": 0.5, "wrong_way": False}}

    for policy in POLICIES:
        for seed, (sr, cr) in enumerate(((0.5, 0.5), (1.0, 0.0))):
            folder = run_dir(tmp_path, policy, seed)
            folder.mkdir(parents=True)
            final = {"mean_length": 10.0, "mean_reward": 1.0, "success_rate": sr}
            episodes = ([episode("success", "straight", 0.3)] * 1 + [episode("collision", "junction", 40.0 + seed)]
                        if seed == 0 else [episode("success", "curve", 0.4)] * 2)
            (folder / "final.json").write_text(json.dumps({"final": final}))
            (folder / "eval_final.json").write_text(json.dumps({**final, "response_time": 1e-3, "collision_rate": cr,
                                                               "episodes": episodes}))
    tables = write_tables(tmp_path, [0, 1])
    row = tables["table4"][0]
    assert row["collision_rate"] == 0.25 and row["success_rate_min"] == 0.5
    assert "lowest seed" in (tmp_path / "table4_evaluation.md").read_text()
    ends = {r["ending"]: r for r in tables["endings"] if r["policy"] == POLICIES[0].label}
    assert ends["success"]["n"] == 3 and ends["success"]["road_kinds"] == {"curve": 2, "straight": 1}
    assert ends["collision"]["n"] == 1 and ends["collision"]["share"] == 0.25
    assert ends["collision"]["median_dist_to_goal_m"] == 40.0
    with open(tmp_path / "table4_endings.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * len(POLICIES) and rows[1]["ending"] == "collision" and rows[1]["ended_junction"] == "1"
    md = (tmp_path / "table4_endings.md").read_text()
    assert f"| {POLICIES[0].label} | collision | 1 | 0.25 | 40.0 | 0.50 | 1 | 0 | 0 | 0 | 0 |" in md


def test_a_preset_can_evaluate_each_run_s_snapshot_ensemble_beside_its_chosen_model(tmp_path):
    from prefnav.rl.ensemble import snapshot_members

    smoke = get_preset("smoke")
    with pytest.raises(ValueError, match="final_policy must be one of"):
        replace(smoke, final_policy="average")
    with pytest.raises(ValueError, match="keep_candidates >= 1"):
        replace(smoke, final_policy="ensemble", train=replace(smoke.train, eval=replace(smoke.train.eval,
                                                                                        keep_candidates=0)))
    chosen = replace(smoke, vae=None, videos=0,  # keeps both periodic snapshots (150 and 300, the final step)
                     train=replace(smoke.train, eval=replace(smoke.train.eval, keep_candidates=2)))
    ensemble = replace(chosen, final_policy="ensemble")
    sac = [POLICIES[2]]
    out = tmp_path / "exp"
    tables = run_experiment(ensemble, PAPER_LEARNED_WEIGHTS, "paper", [0], out, policies=sac)
    folder = run_dir(out, sac[0], 0)
    ev = json.loads((folder / "eval_final.json").read_text())
    members = [str(p.relative_to(folder)) for p in snapshot_members(folder)]
    assert ev["policy_evaluated"] == "ensemble" and ev["ensemble"] == members
    assert members == ["candidates/step_0000000150.zip", "candidates/step_0000000300.zip"]
    assert set(ev["chosen_alone"]) >= {"success_rate", "collision_rate", "mean_length", "response_time"}
    [row] = tables["table4"]
    assert row["success_rate_chosen_alone"] == ev["chosen_alone"]["success_rate"]
    assert row["success_rate"] == ev["success_rate"]
    assert "snapshot ensemble" in (out / "table4_evaluation.md").read_text()
    # a record whose members are not the run's members now (an older listing) is evaluated again
    from prefnav.rl.experiment import final_eval_done

    assert final_eval_done(folder, ensemble)
    (folder / "eval_final.json").write_text(json.dumps({**ev, "ensemble": [*members, "final_model.zip"]}))
    assert not final_eval_done(folder, ensemble)
    (folder / "eval_final.json").write_text('{"policy_evaluated": "ens')  # torn: evaluated again, not an error
    assert not final_eval_done(folder, ensemble)
    # the same runs under a preset that evaluates the chosen model: evaluated again, not trained again
    trained = (folder / "final.json").read_bytes()
    tables = run_experiment(chosen, PAPER_LEARNED_WEIGHTS, "paper", [0], out, policies=sac)
    ev = json.loads((folder / "eval_final.json").read_text())
    assert ev["policy_evaluated"] == "chosen" and "ensemble" not in ev and "chosen_alone" not in ev
    assert (folder / "final.json").read_bytes() == trained
    assert "success_rate_chosen_alone" not in tables["table4"][0]
    assert "evaluation of the best model" in (out / "table4_evaluation.md").read_text()


def test_run_seeds_must_be_some_of_the_seeds_and_learned_policies_need_their_weights(tmp_path):
    import pytest

    from prefnav.rl.experiment import get_policies, run_experiment
    from prefnav.rl.presets import get_preset

    preset = get_preset("smoke")
    for run_seeds in ([2], []):
        with pytest.raises(ValueError, match="run_seeds"):
            run_experiment(preset, {}, "none", [0, 1], tmp_path / "a", run_seeds=run_seeds)
    assert not (tmp_path / "a").exists()
    with pytest.raises(ValueError, match="needs that seed's learned weights"):  # seed 1's study is missing
        run_experiment(preset, {0: [1.0] * 6}, "x", [0, 1], tmp_path / "b", run_seeds=[1],
                       policies=get_policies(["sac_aprl"]))
    assert not (tmp_path / "b").exists()  # refused before the config is written or the VAE is trained
