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
    # `prefnav check` on a training folder: clean, then a torn log line (repaired) and a corrupt checkpoint
    assert main(["check", str(out)]) == 0 and "a training folder" in capsys.readouterr().out
    with open(out / "metrics.jsonl", "ab") as f:
        f.write(b'{"timestep": 3')
    assert main(["check", str(out), "--repair"]) == 0 and "torn final line" in capsys.readouterr().out
    latest = json.loads((out / "checkpoints" / "latest.json").read_text())["dir"]
    (out / "checkpoints" / latest / "model.zip").write_bytes(b"not a zip")
    assert main(["check", str(out), "--repair"]) == 1
    assert "cannot be read" in capsys.readouterr().out


def test_train_command_user_errors(tmp_path, capsys):
    assert main(["train", "--weights", str(tmp_path / "none.json"), "--out", str(tmp_path / "r")]) == 2
    assert "neither" in capsys.readouterr().err
    assert main(["train", "--weights", "hand", "--vae", str(tmp_path / "v.pt"), "--out", str(tmp_path / "r")]) == 2
    assert "no such file" in capsys.readouterr().err


def test_train_takes_every_preset_of_the_registry_and_default(tmp_path):
    from prefnav.features import HAND_DESIGNED_WEIGHTS, PERSONAS_RAW

    for spec, want in (("navigator", PERSONAS_RAW["navigator"]), ("default", HAND_DESIGNED_WEIGHTS)):
        out = tmp_path / spec
        assert main(["train", "--weights", spec, "--steps", "60", "--preset", "smoke", "--out", str(out)]) == 0
        record = json.loads((out / "config.json").read_text())
        assert record["w_raw"] == list(want) and record["train"]["agent"]["algo"] == "sac"


def test_train_refuses_what_the_town_cannot_do(tmp_path, capsys):
    out = tmp_path / "r"
    for argv, match in ((["--weights", "highway"], "missing ['success'"), (["--algo", "dqn", "--weights", "hand"],
                        "discrete action space"), (["--preset", "highway", "--weights", "hand"], "Gymnasium env"),
                        (["--weights", "hand", "--env-kwargs", "{}"], "give --env")):
        assert main(["train", "--out", str(out), *argv]) == 2
        assert match in capsys.readouterr().err
        assert not out.exists()


def test_train_takes_the_task_flags(tmp_path, capsys):
    import json

    out = tmp_path / "cur"
    assert main(["train", "--weights", "navigator", "--preset", "smoke", "--steps", "60", "--curriculum",
                 "40:2,all:0.5", "--relabel", "0.3", "--success-radius-m", "0.5", "--out", str(out)]) == 0
    train = json.loads((out / "config.json").read_text())["train"]
    assert [s["max_route_m"] for s in train["env"]["curriculum"]["stages"]] == [40.0, None]
    assert train["agent"]["relabel"] == 0.3 and train["env"]["town"]["success_radius_m"] == 0.5
    assert (out / "curriculum.jsonl").is_file()
    for argv, msg in ((["--curriculum", "40"], "BOUND_M:RADIUS_M"), (["--curriculum", "70:1,40:2"], "as hard"),
                      (["--relabel", "2"], "relabel"), (["--success-radius-m", "0"], "> 0")):
        assert main(["train", "--weights", "navigator", "--preset", "smoke", "--out", str(tmp_path / "x"),
                     *argv]) == 2
        assert msg in capsys.readouterr().err
