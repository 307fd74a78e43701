import json

from prefnav.cli import main


def test_train_command_smoke_and_resume(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["train", "--algo", "sac", "--weights", "paper", "--steps", "200", "--out", str(out), "--preset", "smoke"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    assert "env steps/s with updates" in printed and "success_rate" in printed
    assert json.loads((out / "final.json").read_text())["num_timesteps"] == 200
    assert main(args) == 2  # the folder holds a run
    assert "resume" in capsys.readouterr().err
    assert main([*args[:6], "300", *args[7:], "--resume"]) == 0
    assert "resumed from 200" in capsys.readouterr().out


def test_train_command_user_errors(tmp_path, capsys):
    assert main(["train", "--weights", str(tmp_path / "none.json"), "--out", str(tmp_path / "r")]) == 2
    assert "neither" in capsys.readouterr().err
    assert main(["train", "--weights", "hand", "--vae", str(tmp_path / "v.pt"), "--out", str(tmp_path / "r")]) == 2
    assert "no such file" in capsys.readouterr().err
