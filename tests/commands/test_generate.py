"""`prefnav generate`: output files and argument errors."""

import csv
import json

import pytest

from prefnav.cli import main
from prefnav.trajectory import TrajectorySet


def test_generate_smoke_writes_outputs(tmp_path):
    out = tmp_path / "gen"
    assert main(["generate", "--out", str(out), "--preset", "smoke", "--seed", "2"]) == 0
    ts = TrajectorySet.load(out / "trajectories.npz")
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["fingerprint"] == ts.fingerprint() and cfg["n"] == ts.n
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert sum(int(r["n"]) for r in rows) == ts.n
    assert (out / "trajectories.png").stat().st_size > 1000


def test_generate_options_reach_the_set(tmp_path):
    out = tmp_path / "g"
    assert main(["generate", "--out", str(out), "--n", "4", "--max-steps", "30", "--town-seed", "1"]) == 0
    ts = TrajectorySet.load(out / "trajectories.npz")
    assert ts.n == 4 and ts.meta["town_config"]["town_seed"] == 1
    assert max(ts.length(i) for i in range(ts.n)) <= 30


@pytest.mark.parametrize("argv", [["--n", "1"], ["--max-steps", "0"], ["--seed", "-1"]])
def test_bad_arguments_exit_2(tmp_path, argv, capsys):
    assert main(["generate", "--out", str(tmp_path / "x"), *argv]) == 2
    assert "error" in capsys.readouterr().err


def test_out_is_a_file(tmp_path):
    f = tmp_path / "f"
    f.write_text("x")
    assert main(["generate", "--out", str(f), "--preset", "smoke"]) == 2



def _same_folder(a, b):
    ta, tb = TrajectorySet.load(a / "trajectories.npz"), TrajectorySet.load(b / "trajectories.npz")
    assert ta.fingerprint() == tb.fingerprint() and ta.meta == tb.meta
    for name in ("phi", "offsets", "states", "actions", "step_phi"):
        assert getattr(ta, name).tobytes() == getattr(tb, name).tobytes(), name
    assert json.loads((a / "config.json").read_text()) == json.loads((b / "config.json").read_text())
    assert (a / "summary.csv").read_bytes() == (b / "summary.csv").read_bytes()


SMALL = ["--n", "14", "--max-steps", "40", "--seed", "3", "--png-trajectories", "0"]


def test_generate_in_two_workers_makes_the_one_process_set_and_resumes_after_a_cut(tmp_path, monkeypatch):
    from prefnav import chunked_generation

    one, two, cut = tmp_path / "one", tmp_path / "two", tmp_path / "cut"
    assert main(["generate", "--out", str(one), *SMALL]) == 0
    assert main(["generate", "--out", str(two), *SMALL, "--workers", "2", "--chunk", "6"]) == 0
    _same_folder(one, two)
    assert not (two / chunked_generation.CHUNKS).exists()  # removed once the set is written
    # a cut after the first chunk (in one process): the rerun rolls only the chunks still missing
    rolled, real = [], chunked_generation._roll

    def roll_then_cut(config, seed, lo, hi, path):
        if rolled:
            raise KeyboardInterrupt
        rolled.append((lo, hi))
        return real(config, seed, lo, hi, path)

    monkeypatch.setattr(chunked_generation, "_roll", roll_then_cut)
    assert main(["generate", "--out", str(cut), *SMALL, "--workers", "1", "--chunk", "6"]) != 0  # interrupted
    assert not (cut / "trajectories.npz").exists()
    assert [p.name for p in (cut / chunked_generation.CHUNKS).glob("drives-*")] == ["drives-0000000-0000006.npz"]
    again = []
    monkeypatch.setattr(chunked_generation, "_roll", lambda *a: again.append(a[2:4]) or real(*a))
    assert main(["generate", "--out", str(cut), *SMALL, "--workers", "1", "--chunk", "6"]) == 0
    assert again == [(6, 12), (12, 14)]
    _same_folder(one, cut)


def test_chunks_never_split_a_group_of_route_variants():
    from prefnav.chunked_generation import chunk_ranges
    from prefnav.generation import GenerationConfig

    ranges = chunk_ranges(GenerationConfig(n=50), 4)  # 5 groups of 6 variants, then 20 drives alone
    assert ranges[:5] == [(0, 6), (6, 12), (12, 18), (18, 24), (24, 30)] and ranges[-1][1] == 50
    assert all(hi - lo == 4 for lo, hi in ranges[5:])


@pytest.mark.parametrize("argv", [["--workers", "0"], ["--chunk", "6"], ["--workers", "2", "--sim", "carla"]])
def test_bad_worker_arguments_exit_2(tmp_path, argv, capsys):
    assert main(["generate", "--out", str(tmp_path / "x"), "--n", "4", *argv]) == 2
    assert "error" in capsys.readouterr().err

# --- --sim carla, against the fake `carla` module (tests/sim/fake_carla.py) -------------------------------------------

CARLA = ["--sim", "carla", "--carla-timeout-s", "0.5"]


def test_generate_on_carla_writes_the_same_files(tmp_path, fake_server):
    out = tmp_path / "c"
    assert main(["generate", "--out", str(out), "--n", "10", "--max-steps", "400", "--seed", "3", *CARLA]) == 0
    ts = TrajectorySet.load(out / "trajectories.npz")
    meta = ts.meta
    assert ts.n == 10 and meta["source"] == "carla" and meta["resimulate"] is None and "town_config" not in meta
    assert meta["carla_config"]["camera"] is False and meta["carla_config"]["max_steps"] == 400
    assert meta["carla_config"]["timeout_s"] == 0.5 and meta["carla_map"].endswith("Town10HD_Opt")
    n_spawn = len(fake_server.spawn_points)
    pairs = zip(meta["start"], meta["goal"], strict=True)
    assert all(0 <= s < n_spawn and 0 <= g < n_spawn and s != g for s, g in pairs)
    assert len(meta["episode_seed"]) == 10 and len(meta["goal_xy"]) == 10
    assert meta["state_names"] == ["x_m", "y_m", "yaw_rad", "speed_kmh", "accel_mps2", "dist_to_goal_m"]
    assert ts.states.shape == (ts.offsets[-1], 6) and ts.actions.shape == (ts.offsets[-1], 2)
    modular = [i for i, k in enumerate(ts.kinds) if k == "modular"]
    assert modular and all(ts.outcomes[i] == "success" for i in modular)
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["sim"] == "carla" and cfg["fingerprint"] == ts.fingerprint() and cfg["town_config"] is None
    rows = list(csv.DictReader(open(out / "summary.csv")))
    assert sum(int(r["n"]) for r in rows) == ts.n
    assert (out / "trajectories.png").stat().st_size > 1000
    # camera off while generating; the server is left as found
    assert not any(a.type_id == "sensor.camera.rgb" for a in fake_server.actors.values())
    assert fake_server.alive_actors() == [] and fake_server.settings.synchronous_mode is False


def test_generate_on_carla_is_deterministic(tmp_path, fake_server):
    a, b = tmp_path / "a", tmp_path / "b"
    assert main(["generate", "--out", str(a), "--n", "4", "--max-steps", "60", *CARLA]) == 0
    assert main(["generate", "--out", str(b), "--n", "4", "--max-steps", "60", *CARLA]) == 0
    ta, tb = TrajectorySet.load(a / "trajectories.npz"), TrajectorySet.load(b / "trajectories.npz")
    assert ta.fingerprint() == tb.fingerprint() and ta.meta["start"] == tb.meta["start"]


def test_flags_win_over_env_vars_which_win_over_defaults(monkeypatch):
    import argparse

    from prefnav.commands.simargs import add_sim_arguments, carla_config

    parser = argparse.ArgumentParser()
    add_sim_arguments(parser)
    env = {"CARLA_HOST": "envhost", "CARLA_PORT": "2100", "CARLA_TIMEOUT_S": "7"}
    cfg = carla_config(parser.parse_args(["--sim", "carla", "--carla-port", "2200"]), environ=env, max_steps=9)
    assert (cfg.host, cfg.port, cfg.timeout_s, cfg.town, cfg.max_steps) == ("envhost", 2200, 7.0, "Town10HD_Opt", 9)
    cfg = carla_config(parser.parse_args(["--carla-host", "h", "--carla-town", "Town03"]), environ=env)
    assert (cfg.host, cfg.port, cfg.town) == ("h", 2100, "Town03")
    assert parser.parse_args([]).sim == "town"
    assert carla_config(parser.parse_args([]), environ={}).host == "localhost"
    monkeypatch.setenv("CARLA_HOST", "fromenv")
    assert carla_config(parser.parse_args([])).host == "fromenv"  # os.environ by default


@pytest.mark.parametrize("argv, env, needle", [
    (["--carla-port", "2999"], {}, "localhost:2999"),          # nothing listens there
    ([], {"CARLA_HOST": "nowhere"}, "nowhere:2000"),           # the env var is used
    ([], {"CARLA_PORT": "abc"}, "CARLA_PORT"),                 # a bad env var
    (["--carla-port", "70000"], {}, "port"),                   # a bad flag
])
def test_carla_errors_exit_2_without_traceback(tmp_path, fake_server, monkeypatch, capsys, argv, env, needle):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    assert main(["generate", "--out", str(tmp_path / "x"), "--n", "2", *CARLA, *argv]) == 2
    err = capsys.readouterr().err
    assert "error" in err and needle in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_generate_on_carla_without_the_client_says_what_to_install(tmp_path, monkeypatch, capsys):
    import sys

    monkeypatch.setitem(sys.modules, "carla", None)  # `import carla` raises ImportError
    assert main(["generate", "--out", str(tmp_path / "x"), "--n", "2", "--sim", "carla"]) == 2
    assert "pip install" in capsys.readouterr().err
