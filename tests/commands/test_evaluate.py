import json

from prefnav.cli import main


def test_evaluate_command_smoke(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(["train", "--algo", "drlndt", "--weights", "hand", "--steps", "150", "--out", str(run),
                 "--preset", "smoke"]) == 0
    capsys.readouterr()
    assert main(["evaluate", "--model", str(run / "best_model.zip"), "--episodes", "2", "--videos", "1"]) == 0
    assert "response_time" in capsys.readouterr().out
    result = json.loads((run / "evaluate" / "evaluation.json").read_text())
    assert result["n_episodes"] == 2 and result["response_time"] > 0 and len(result["videos"]) == 1
    assert main(["evaluate", "--model", str(tmp_path / "missing.zip")]) == 2
