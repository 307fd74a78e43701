import csv
import json

import pytest
from crashing import Crash

from prefnav.features import PAPER_LEARNED_WEIGHTS
from prefnav.rl.envs import make_env
from prefnav.rl.evaluate import run_episodes, summarize
from prefnav.rl.presets import Preset
from prefnav.rl.run_folder import read_run
from prefnav.rl.select import read_selection, run_candidates, select_model
from prefnav.rl.train import train
from prefnav.rl.train_config import EvalConfig, TrainConfig, seed_ranges_overlap, with_overrides


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _top_steps(out, k):
    rows = [(float(r["mean_reward"]), int(r["timestep"])) for r in _rows(out / "eval.csv")]
    return sorted(s for _, s in sorted(rows, key=lambda c: (-c[0], -c[1]))[:k])


def _kept_steps(out):
    return sorted(int(p.stem.removeprefix("step_")) for p in (out / "candidates").glob("step_*.zip"))


def _score(out, model_name, episodes, seed):
    run = read_run(out)
    env = make_env(run.spec)
    try:
        return summarize(run_episodes(run.load_model(out / model_name), env, episodes, seed, run.spec.reward_scale))
    finally:
        env.close()


def test_seed_ranges_and_their_refusals():
    assert seed_ranges_overlap((10, 5), (14, 3)) and not seed_ranges_overlap((10, 5), (15, 3))
    with pytest.raises(ValueError, match="overlap the periodic evaluation"):
        EvalConfig(eval_seed=10_000, eval_episodes=20, select_episodes=5, select_seed=10_019)
    with pytest.raises(ValueError, match="keep_candidates must be >= 0"):
        EvalConfig(keep_candidates=-1)
    EvalConfig(eval_seed=10_000, eval_episodes=20, select_episodes=5, select_seed=10_020)
    ev = {"eval_seed": 10_000, "eval_episodes": 20, "select_episodes": 50, "select_seed": 20_000}
    with pytest.raises(ValueError, match="overlap the validation"):
        Preset("p", TrainConfig(eval=EvalConfig(**ev)), final_eval_seed=20_049, final_eval_episodes=5, videos=0)
    with pytest.raises(ValueError, match="overlap the periodic evaluation"):
        Preset("p", TrainConfig(eval=EvalConfig(**ev)), final_eval_seed=9_990, final_eval_episodes=11, videos=0)
    Preset("p", TrainConfig(eval=EvalConfig(**ev)), final_eval_seed=50_000, final_eval_episodes=50, videos=0)


@pytest.fixture
def choosing(tiny_config):
    return with_overrides(tiny_config, eval={"eval_freq": 40, "checkpoint_freq": 80, "keep_candidates": 2,
                                             "select_episodes": 2, "select_seed": 20_000})


def test_a_run_keeps_its_best_snapshots_and_chooses_on_validation_episodes(tmp_path, choosing):
    out = tmp_path / "run"
    train(choosing, PAPER_LEARNED_WEIGHTS, out)
    assert len(_rows(out / "eval.csv")) == 6  # 40, 80, ..., 240
    assert _kept_steps(out) == _top_steps(out, 2)
    record = read_selection(out)
    names = [r["model"] for r in record["candidates"]]
    assert names[:2] == [f"candidates/step_{s:010d}.zip" for s in _kept_steps(out)]
    assert ("final_model.zip" in names) == (240 not in _kept_steps(out))  # the final step is scored once
    chosen = [r for r in record["candidates"] if r["chosen"]]
    assert len(chosen) == 1 and chosen[0]["model"] == record["chosen"]
    assert chosen[0]["mean_reward"] == max(r["mean_reward"] for r in record["candidates"])
    assert (out / "best_model.zip").read_bytes() == (out / record["chosen"]).read_bytes()
    again = _score(out, "best_model.zip", 2, 20_000)  # the validation figures are the model's own
    assert again["mean_reward"] == pytest.approx(chosen[0]["mean_reward"])
    assert [r["model"] for r in _rows(out / "selection.csv")] == names
    assert (out / "final.json").is_file()


def test_a_crashed_run_forgets_the_snapshots_of_steps_it_trains_again(tmp_path, choosing):
    out = tmp_path / "run"
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(choosing, PAPER_LEARNED_WEIGHTS, out, extra_callbacks=[Crash(230)])  # checkpoint at 160; evals to 200
    assert set(_top_steps(out, 2)) <= set(_kept_steps(out))  # and those displaced since the checkpoint
    train(choosing, PAPER_LEARNED_WEIGHTS, out, resume=True)
    assert [int(r["timestep"]) for r in _rows(out / "eval.csv")] == [40, 80, 120, 160, 200, 240]
    assert _kept_steps(out) == _top_steps(out, 2)  # none left from the first 200
    assert read_selection(out)["chosen"] in {r["model"] for r in read_selection(out)["candidates"]}


def test_snapshots_of_other_names_and_bad_records_are_refused_or_ignored(tmp_path, tiny_config):
    out = tmp_path / "run"
    train(with_overrides(tiny_config, eval={"eval_freq": 120, "checkpoint_freq": 120}), PAPER_LEARNED_WEIGHTS, out)
    (out / "candidates").mkdir()
    (out / "candidates" / "step_notes.zip").write_text("not a model")
    names = [c.name for c in run_candidates(out, 240)]
    assert names[-1] == "final_model.zip" and all("notes" not in n for n in names)
    (out / "selection.json").write_text(json.dumps({"chosen": 3}))
    with pytest.raises(ValueError, match="not a selection record"):
        read_selection(out)
    with pytest.raises(ValueError, match="at least one validation episode"):
        select_model(out, 0, 20_000, 240)


def test_the_kept_snapshots_are_the_best_so_far_and_a_resume_drops_later_ones(tmp_path):
    from prefnav.rl.callbacks import PeriodicEval, candidate_path

    def save(model, path):
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(str(model))

    ev = PeriodicEval(tmp_path, None, 10, 1, 0, 1.0, save=save, keep=2)
    for step, reward in [(10, 1.0), (20, 3.0), (30, 2.0), (40, 0.5), (50, 2.5)]:
        ev.model = f"model at {step}"
        ev._keep(reward, step)
        if step == 30:
            state = ev.state_dict()
    assert ev.kept == [(3.0, 20), (2.5, 50)] and candidate_path(tmp_path, 50).read_text() == "model at 50"
    assert _kept_steps(tmp_path) == [20, 30, 50]  # 30 was displaced after the last checkpoint, which names it
    ev.load_state_dict(state)  # back to step 30: the snapshot of step 50 is of a future trained again
    assert ev.kept == [(3.0, 20), (2.0, 30)] and _kept_steps(tmp_path) == [20, 30]
    ev.model = "model at 40"
    ev._keep(2.5, 40)
    ev.state_dict()  # a checkpoint: what was displaced since goes
    assert ev.kept == [(3.0, 20), (2.5, 40)] and _kept_steps(tmp_path) == [20, 40]
    candidate_path(tmp_path, 40).unlink()  # lost between removing and switching checkpoints
    ev.load_state_dict({**state, "kept": [[3.0, 20], [2.5, 40]]})
    assert ev.kept == [(3.0, 20)]


def test_a_run_stopped_while_choosing_chooses_again_and_keeps_its_periodic_best(tmp_path, tiny_config):
    config = with_overrides(tiny_config, eval={"eval_freq": 40, "checkpoint_freq": 80, "select_episodes": 2})
    out = tmp_path / "run"
    train(config, PAPER_LEARNED_WEIGHTS, out)
    first = read_selection(out)
    periodic_best = (out / first["candidates"][0]["model"]).read_bytes()
    (out / "final.json").unlink()  # as if stopped after installing the choice, before final.json
    (out / "selection.json").unlink()
    train(config, PAPER_LEARNED_WEIGHTS, out, resume=True)
    again = read_selection(out)
    assert [r["model"] for r in again["candidates"]] == [r["model"] for r in first["candidates"]]
    assert (out / again["candidates"][0]["model"]).read_bytes() == periodic_best
    assert [r["mean_reward"] for r in again["candidates"]] == [r["mean_reward"] for r in first["candidates"]]
