"""The experiment on a local Ray cluster (one for the module): 2-run smoke experiments against the in-process one."""

import json
import shutil
from dataclasses import replace

import pytest

pytest.importorskip("ray")

from prefnav.cli import main  # noqa: E402
from prefnav.features import FEATURE_NAMES, HAND_DESIGNED_WEIGHTS, PAPER_LEARNED_WEIGHTS  # noqa: E402
from prefnav.rl.executors import RayExecutor, RaySettings  # noqa: E402
from prefnav.rl.experiment import (  # noqa: E402
    RunsFailedError,
    get_policies,
    run_dir,
    run_experiment,
)
from prefnav.rl.presets import get_preset  # noqa: E402

# ray.init starts its processes by fork + exec; JAX (imported by other tests) warns at any fork
pytestmark = pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")
POLICIES = get_policies(["sac_aprl", "sac_hand"])  # the two SAC runs of seed 0
TIMING = ("response_time", "response_time_std")  # measured seconds, not results


@pytest.fixture(scope="module")
def ray_cluster():
    with RayExecutor(RaySettings(num_cpus=2)) as ex:
        yield ex


@pytest.fixture(scope="module")
def smoke():
    return replace(get_preset("smoke"), videos=0)


@pytest.fixture(scope="module")
def in_process(tmp_path_factory, smoke):
    """The 2-run smoke experiment (VAE first) in this process: the reference."""
    out = tmp_path_factory.mktemp("in_process") / "exp"
    _as_in_a_fresh_process()
    return out, run_experiment(smoke, PAPER_LEARNED_WEIGHTS, "paper", [0], out, policies=POLICIES)


def _as_in_a_fresh_process():
    """The VAE trains on the driver and its initial weights come from torch's global generator: give both
    experiments of this one test process the same generator state and threads, as two `prefnav` commands have."""
    import torch

    torch.manual_seed(0)
    torch.set_num_threads(1)


def _results(tables):
    return {name: [{k: v for k, v in row.items() if k not in TIMING} for row in rows] for name, rows in tables.items()}


def test_workers_import_the_drivers_prefnav(ray_cluster):
    import prefnav

    (outcome,) = ray_cluster.map(eval, ["__import__('prefnav').__file__"])
    assert outcome.ok and outcome.value == prefnav.__file__


@pytest.mark.slow
def test_ray_gives_the_in_process_tables_and_resumes_an_interrupted_run(ray_cluster, smoke, in_process, tmp_path):
    ref_out, ref = in_process
    out, log = tmp_path / "exp", []

    def run():
        return run_experiment(smoke, PAPER_LEARNED_WEIGHTS, "paper", [0], out, policies=POLICIES,
                              executor=ray_cluster, log=log.append)

    _as_in_a_fresh_process()
    assert _results(run()) == _results(ref)  # the VAE trained on the driver, the runs as tasks: same results
    assert (out / "fig8.png").read_bytes() == (ref_out / "fig8.png").read_bytes()
    for policy in POLICIES:
        for name in ("metrics.jsonl", "eval.jsonl"):  # the curves step by step (steps_per_s is a timing)
            rows = [[{k: v for k, v in json.loads(line).items() if k != "steps_per_s"}
                     for line in (run_dir(o, policy, 0) / name).read_text().splitlines()] for o in (out, ref_out)]
            assert rows[0] == rows[1]
    runs = json.loads((out / "runs.json").read_text())
    assert [r["state"] for r in runs] == ["training", "training"] and all(r["cpu_s"] > 0 for r in runs)
    assert any("finished in" in line for line in log)
    cut = run_dir(out, POLICIES[0], 0)  # as if its task was stopped after the last checkpoint: resubmitted, resumed
    (cut / "final.json").unlink()
    (cut / "eval_final.json").unlink()
    assert _results(run()) == _results(ref)
    assert json.loads((cut / "final.json").read_text())["resumed_from"] == smoke.train.agent.steps
    assert [r["state"] for r in json.loads((out / "runs.json").read_text())] == ["resuming", "done"]


def test_a_failing_run_is_reported_and_the_other_completes(ray_cluster, smoke, tmp_path):
    preset, out = replace(smoke, vae=None), tmp_path / "exp"
    bad = run_dir(out, POLICIES[1], 0)  # a run warm-started elsewhere, with the run's config and weights: the
    bad.mkdir(parents=True)  # experiment's folder check lets it through, and train() in the task refuses it
    bad.joinpath("config.json").write_text(json.dumps({"train": preset.train_config(POLICIES[1], 0, None).to_dict(),
                                                       "w_raw": HAND_DESIGNED_WEIGHTS.tolist(),
                                                       "feature_names": list(FEATURE_NAMES),
                                                       "weights_source": "hand", "warm_start": "elsewhere"}))
    with pytest.raises(RunsFailedError) as err:
        run_experiment(preset, PAPER_LEARNED_WEIGHTS, "paper", [0], out, policies=POLICIES, executor=ray_cluster)
    (failure,) = err.value.failures
    assert failure.job.policy.key == "sac_hand" and "config differs" in failure.error
    assert "1 of 2 runs failed" in str(err.value)
    good = run_dir(out, POLICIES[0], 0)
    assert (good / "final.json").is_file() and (good / "eval_final.json").is_file()
    runs = {r["policy"]: r for r in json.loads((out / "runs.json").read_text())}
    assert runs["sac_hand"]["state"] == "failed" and "ValueError" in runs["sac_hand"]["traceback"]
    assert runs["sac_aprl"]["state"] == "training" and not (out / "table4_evaluation.csv").exists()


def test_the_command_runs_on_the_cluster_and_reports_failures(ray_cluster, in_process, tmp_path, capsys):
    ref_out, _ = in_process
    out = tmp_path / "exp"
    shutil.copytree(ref_out, out)
    argv = ["experiment", "--preset", "smoke", "--weights", "paper", "--seeds", "1", "--policies",
            "sac_aprl,sac_hand", "--executor", "ray", "--out", str(out)]
    assert main(argv) == 0  # every run done: the tasks only find that out
    printed = capsys.readouterr().out
    assert "SAC + APRL" in printed and "DRLNDT" not in printed
    shutil.rmtree(run_dir(out, POLICIES[1], 0) / "checkpoints")
    (run_dir(out, POLICIES[1], 0) / "best_model.zip").unlink()  # final.json stays: the final evaluation fails
    (run_dir(out, POLICIES[1], 0) / "eval_final.json").unlink()
    assert main(argv) == 1
    printed = capsys.readouterr().out
    assert "1 of 2 runs failed" in printed and "SAC (hand weights) seed 0" in printed


def test_runs_asking_for_a_gpu_the_cluster_lacks_are_refused(ray_cluster):
    from prefnav.errors import UsageError

    with pytest.raises(UsageError, match="asks for 1 GPU, but the Ray cluster has 0"):
        RayExecutor(RaySettings(gpus=1.0)).start()
    (outcome,) = ray_cluster.map(eval, ["1 + 1"])  # the module's cluster is still up
    assert outcome.value == 2
