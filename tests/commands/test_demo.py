import json

import pytest

from prefnav.cli import main
from prefnav.demo import DemoConfig, DemoHooks, run_demo


def test_demo_smoke_runs_every_stage_and_resumes(tmp_path):
    out = tmp_path / "demo"
    assert main(["demo", "--preset", "smoke", "--out", str(out)]) == 0
    report = (out / "report.md").read_text()
    for section in ("Query trajectories", "Learned reward weights", "SAC trained", "Evaluation", "Episode endings"):
        assert section in report
    weights = json.loads((out / "preference" / "weights.json").read_text())
    assert weights["n_answers"] <= 4 and weights["stopped_because"] in ("target", "budget")
    assert "**Verdict.**" in report and "A person's time" in report
    assert "**The person, as the study saw them:** rationality β ≈" in report  # the inferred person model
    gen = json.loads((out / "trajectories" / "config.json").read_text())
    assert gen["protocol"] == "designed"
    assert json.loads((out / "preference" / "config.json").read_text())["session"]["optimizer"] == "information_rate"
    assert json.loads((out / "evaluate" / "evaluation.json").read_text())["n_episodes"] == 2
    assert (out / "training.png").is_file()
    before = (out / "preference" / "answers.jsonl").read_bytes()
    # a second run resumes: every stage is done, nothing is redone or rewritten
    assert main(["demo", "--preset", "smoke", "--out", str(out)]) == 0
    assert (out / "preference" / "answers.jsonl").read_bytes() == before
    # the library function the command calls: every stage is done, so each is skipped and the report rewritten
    stages: list[tuple[str, bool]] = []
    hooks = DemoHooks(stage=lambda title, done: stages.append((title, done)))
    result = run_demo(out, DemoConfig(preset="smoke"), hooks)
    assert [done for _, done in stages] == [True] * 4 and stages[0][0].startswith("1/4 generate")
    assert result.report == out / "report.md" and result.report.is_file()
    # the training stage is `prefnav train` with the demo's settings: the same run record
    record = json.loads((out / "sac" / "config.json").read_text())
    assert record["train"]["agent"]["backend"] == "sbx" and record["train"]["agent"]["relabel"] == 0.5
    cli = tmp_path / "cli"
    assert main(["train", "--algo", "sac", "--weights", str(out / "preference" / "weights.json"), "--preset", "smoke",
                 "--seed", "0", "--relabel", "0.5", "--backend", "sbx", "--steps", "60", "--out", str(cli)]) == 0
    same = json.loads((cli / "config.json").read_text())
    same["train"]["agent"]["steps"] = record["train"]["agent"]["steps"]
    assert same == record


@pytest.mark.slow  # ≈ 8 s; the loop itself is covered by tests/test_closed_loop.py and tests/commands/test_loop.py
def test_demo_with_rounds_runs_the_closed_loop(tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", "--preset", "smoke", "--rounds", "1", "--backend", "sb3", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "round 1: the policy" in err and "success_rate" in err
    result = json.loads((out / "loop" / "result.json").read_text())
    assert result["rounds"] == 1 and len(result["round_lines"]) == 1
    assert "round 1:" in (out / "report.md").read_text()
    assert main(["demo", "--preset", "smoke", "--rounds", "-1", "--out", str(tmp_path / "x")]) == 2


@pytest.mark.parametrize("fields, message", [({"rounds": -1}, "--rounds must be >= 0"),
                                             ({"stop_at": 1.0}, "--stop-at must be in (0, 1)"),
                                             ({"rounds": 1, "sim": "town10hd"}, "--rounds runs on the embedded town"),
                                             ({"preset": "huge"}, "unknown demo preset")])
def test_a_demo_config_is_checked_when_made(fields, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        DemoConfig(**fields)
