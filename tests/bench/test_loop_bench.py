import json

from prefnav.cli import main


def test_loop_bench_smoke(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--out", str(out)]) == 0
    err = capsys.readouterr().err
    assert "| one_shot |" in err and "| loop |" in err and "One round of the loop" in err
    summary = json.loads((out / "summary.json").read_text())
    answers = summary["loop"]["answers"]
    assert summary["one_shot"]["answers"] == answers and 5 <= answers[0] <= 6  # the loop's count in both arms
    assert (out / "seed_0" / "pool" / "trajectories.npz").is_file()
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--only-seeds", "3", "--out", str(out)]) == 2
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--arms", "loop,oracle", "--out", str(out)]) == 2
    # the ablation arm: the loop's answer count, every query chosen by the loop's ask-on optimizer
    assert main(["bench", "loop", "--preset", "smoke", "--seeds", "1", "--arms", "loop,one_shot_signs",
                 "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["one_shot_signs"]["answers"] == answers
    study = json.loads((out / "seed_0" / "one_shot_signs" / "study" / "config.json").read_text())
    assert study["session"]["optimizer"] == "sign_information_rate"
