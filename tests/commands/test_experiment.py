import numpy as np
import pytest

from prefnav.cli import main


def test_experiment_command_smoke(tmp_path, capsys):
    out = tmp_path / "exp"
    assert main(["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "SAC + APRL" in printed and "DRLNDT + APRL" in printed
    md = (out / "table4_evaluation.md").read_text()
    assert "response_time" in md and "SAC (hand weights)" in md
    assert (out / "fig8.png").stat().st_size > 10_000
    assert (out / "vae" / "vae.pt").is_file()
    assert main(["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "0", "--out", str(out)]) == 2
    capsys.readouterr()
    before = sorted(p.name for p in (out / "runs" / "sac_aprl" / "seed_0").iterdir())
    # the same folder under a changed preset (another goal radius) is refused before any run starts
    assert main(["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "1", "--success-radius-m", "1.0",
                 "--out", str(out)]) == 2
    assert "another train config than the smoke preset" in capsys.readouterr().err
    assert sorted(p.name for p in (out / "runs" / "sac_aprl" / "seed_0").iterdir()) == before


def test_run_seeds_runs_part_of_an_experiment_and_the_full_call_writes_the_tables(tmp_path, capsys):
    gen, out = tmp_path / "gen", tmp_path / "exp"
    assert main(["generate", "--out", str(gen), "--preset", "smoke", "--seed", "1"]) == 0
    argv = ["experiment", "--preset", "smoke", "--learn-from", str(gen), "--seeds", "2", "--policies", "sac_hand",
            "--out", str(out)]
    for bad in ("2", "0,0", "one", "-1"):  # checked before anything runs
        assert main([*argv, "--run-seeds", bad]) == 2
        assert "--run-seeds must be" in capsys.readouterr().err
    assert not out.exists()
    assert main([*argv, "--run-seeds", "1"]) == 0
    assert "tables are written by the same command without --run-seeds" in " ".join(capsys.readouterr().out.split())
    runs = out / "runs" / "sac_hand"
    assert sorted(p.name for p in runs.iterdir()) == ["seed_1"] and not (out / "table4_evaluation.md").exists()
    before = (runs / "seed_1" / "final.json").read_bytes()
    assert main(argv) == 0  # every seed: seed 0 is trained, seed 1 is resumed (done), the tables are written
    assert (runs / "seed_1" / "final.json").read_bytes() == before
    printed = " ".join(capsys.readouterr().out.split())
    assert "policy SAC (hand weights), seeds 2" in printed and (out / "table4_evaluation.md").is_file()
    assert not (out / "preference").exists()  # the hand weights alone need no study


@pytest.mark.slow  # ≈ 40 s: two seeds each learn a study and train; the smoke test below covers the command
def test_experiment_learns_weights_per_seed_and_refuses_stale_runs(tmp_path, capsys):
    import csv
    import json

    gen, out = tmp_path / "gen", tmp_path / "exp"
    assert main(["generate", "--out", str(gen), "--preset", "smoke", "--seed", "1"]) == 0
    argv = ["experiment", "--preset", "smoke", "--learn-from", str(gen), "--queries", "3", "--seeds", "2",
            "--success-radius-m", "1.5", "--out", str(out)]
    assert main(argv) == 0
    rows = list(csv.DictReader(open(out / "learned_weights.csv")))
    assert [r["seed"] for r in rows] == ["0", "1"]
    for r in rows:  # each row is that seed's study: its learned weights and their cosine with the person's w*
        study = out / "preference" / f"seed_{r['seed']}"
        learned = json.loads((study / "weights.json").read_text())
        w_true = np.array(json.loads((study / "study.json").read_text())["w_true_scaled"])
        w_hat = np.array(learned["w_scaled"])
        want = w_hat @ w_true / (np.linalg.norm(w_hat) * np.linalg.norm(w_true))
        assert float(r["cosine_with_w_true"]) == pytest.approx(want, abs=1e-9)
        assert [float(r[f"w_raw_{n}"]) for n in learned["feature_names"]] == pytest.approx(learned["w_raw"])
    w = {s: json.loads((out / "preference" / f"seed_{s}" / "weights.json").read_text())["w_raw"] for s in (0, 1)}
    assert w[0] != w[1]  # each seed answered its own study
    for s in (0, 1):  # and its APRL runs were trained on that seed's weights
        assert json.loads((out / "runs" / "sac_aprl" / f"seed_{s}" / "config.json").read_text())["w_raw"] == w[s]
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["learned_per_seed"] is True and cfg["preset"]["town"]["success_radius_m"] == 1.5
    # a rerun resumes (nothing to do); the same folder with other weights is refused, nothing retrained
    before = (out / "runs" / "sac_aprl" / "seed_0" / "final.json").read_bytes()
    assert main(argv) == 0
    capsys.readouterr()
    assert main(["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "1", "--out", str(out)]) == 2
    assert "trained with w_raw" in capsys.readouterr().err
    assert (out / "runs" / "sac_aprl" / "seed_0" / "final.json").read_bytes() == before


def test_experiment_needs_one_weight_source(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["experiment", "--preset", "smoke", "--seeds", "1", "--out", str(tmp_path / "x")])
    assert "--weights" in capsys.readouterr().err


@pytest.mark.parametrize("extra, says", [
    (["--ray-address", "127.0.0.1:6379"], "--ray-address needs --executor ray"),
    (["--gpus"], "--gpus needs --executor ray"),
    (["--executor", "ray", "--gpus", "0"], "--gpus must be > 0"),
    (["--executor", "ray", "--sim", "carla"], "one world"),
    (["--policies", "sac_aprl,ppo"], "unknown policies ['ppo']"),
])
def test_executor_flags_are_checked_before_anything_runs(tmp_path, capsys, extra, says):
    out = tmp_path / "exp"
    assert main(["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "1", "--out", str(out),
                 *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1 and not out.exists()


def test_ray_missing_or_unreachable_is_one_line(tmp_path, capsys, monkeypatch):
    import socket
    import sys

    argv = ["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "1", "--out", str(tmp_path / "x"),
            "--executor", "ray"]
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    pytest.importorskip("ray")
    assert main(argv + ["--ray-address", f"127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err.strip()
    assert f"no Ray cluster answers at 127.0.0.1:{port}" in err and len(err.splitlines()) == 1
    monkeypatch.setitem(sys.modules, "ray", None)
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "pip install 'prefnav[ray]'" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "x").exists()
