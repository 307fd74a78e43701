import csv
import json

import pytest

from prefnav.cli import main


def test_bench_study_smoke(tmp_path, capsys):
    out = tmp_path / "b"
    assert main(["bench", "study", "--preset", "smoke", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "human min" in text and "posterior std per feature" in text
    summary = json.loads((out / "summary.json").read_text())
    arms = {a["arm"]: a for a in summary["arms"]}
    assert set(arms) == {"paper", "ours"} and all(a["studies"] == 2 for a in arms.values())
    for a in arms.values():
        assert 0 < a["median_human_min"] and -1 <= a["median_cosine"] <= 1 and a["median_answers"] <= 6
        assert 0 <= a["frac_any_wrong_sign"] <= 1 and a["calibration_error"] >= 0
    studies = list(csv.DictReader(open(out / "studies.csv")))
    assert len(studies) == 4 and {s["stopped_because"] for s in studies} <= {"fixed_count", "budget", "target"}
    ours = [s for s in studies if s["arm"] == "ours"]
    assert all(s["reference"] == "long_time" for s in ours)  # the designed pool's endings: one reference
    assert (out / "calibration.png").stat().st_size > 1000
    assert json.loads((out / "config.json").read_text())["arm_definitions"]["ours"][0] == "designed"


@pytest.mark.parametrize("argv,msg", [(["--arms", "paper,clever"], "unknown arms"),
                                      (["--true-weights", "reckless"], "unknown personas")])
def test_bench_study_bad_input(tmp_path, capsys, argv, msg):
    assert main(["bench", "study", "--preset", "smoke", "--out", str(tmp_path / "b")] + argv) == 2
    assert msg in capsys.readouterr().err


def test_bench_study_teachers_smoke(tmp_path, capsys):
    """2 teachers × the fixed and inferred person model × 1 seed on the smoke preset's tiny pool: the per-study
    files, the tables and their columns; a rerun skips the studies found and other settings are refused."""
    from prefnav.bench.teachers import COLUMNS, FIT_AT, study_path

    out = tmp_path / "t"
    argv = ["bench", "study", "--preset", "smoke", "--seeds", "1", "--first-seed", "3", "--teachers",
            "oracle,noisy_0.3", "--out", str(out)]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert all(c.split()[0] in text for c in COLUMNS) and "4 studies run" in text
    for teacher in ("oracle", "noisy_0.3"):
        for arm in ("fixed", "inferred"):
            assert study_path(out, teacher, arm, 3).is_file()
    summary = json.loads((out / "summary.json").read_text())["rows"]
    assert [(r["teacher"], r["arm"]) for r in summary] == [("oracle", "fixed"), ("oracle", "inferred"),
                                                          ("noisy_0.3", "fixed"), ("noisy_0.3", "inferred")]
    cols = {"target_stops", "target_stops_low_cosine", "median_cosine", "calibration_target", "calibration_all",
            "wrong_success_collision_target", "wrong_success_collision_all", "median_answers", "median_minutes",
            "beta_fitted", f"beta_at_{FIT_AT}", "beta_true", "lapse_fitted", f"lapse_at_{FIT_AT}", "lapse_true"}
    assert all(cols <= set(r) for r in summary) and all(r["median_answers"] <= 6 for r in summary)
    assert [r["beta_true"] for r in summary][2:] == [0.3, 0.3]
    inferred = [r for r in summary if r["arm"] == "inferred"]
    assert all(r["beta_fitted"] > 0 and 0 <= r["lapse_fitted"] <= 1 for r in inferred)
    studies = list(csv.DictReader(open(out / "studies.csv")))
    assert len(studies) == 4 and {s["persona"] for s in studies} == {"navigator"}  # seed 3: 3 mod 3
    assert len(list(csv.DictReader(open(out / "summary.csv")))) == 4
    assert {int(r["n_answers"]) for r in csv.DictReader(open(out / "answers.csv"))} <= set(range(1, 7))
    assert main(argv) == 0 and "0 studies run, 4 in the tables" in capsys.readouterr().out
    assert main(argv + ["--true-weights", "cautious"]) == 2
    assert "other settings (personas)" in capsys.readouterr().err


def test_bench_study_unknown_teacher(tmp_path, capsys):
    assert main(["bench", "study", "--preset", "smoke", "--teachers", "oracle,sleepy", "--out",
                 str(tmp_path / "t")]) == 2
    assert "unknown teacher" in capsys.readouterr().err


def test_bench_study_teachers_with_attention_checks(tmp_path, capsys):
    """--check-every K puts attention checks into the person-model arms (SessionConfig.check_every); a folder made
    with them is not resumed without them."""
    out = tmp_path / "t"
    argv = ["bench", "study", "--preset", "smoke", "--seeds", "1", "--first-seed", "3", "--teachers", "oracle",
            "--arms", "inferred", "--out", str(out)]
    assert main([*argv, "--check-every", "2"]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["overrides"]["check_every"] == 2 and config["overrides"]["n_queries"] == 6  # the preset's kept
    capsys.readouterr()
    assert main(argv) == 2 and "other settings" in capsys.readouterr().err


def test_about_n_more_is_checked_against_the_answers_actually_given():
    from prefnav.bench.teachers import more_answers_check

    stops = [{"teacher": "t", "arm": "a", "seed": 0, "stopped_because": "target", "n_answers": 30},
             {"teacher": "t", "arm": "a", "seed": 1, "stopped_because": "budget", "n_answers": 150}]
    answers = [{"teacher": "t", "arm": "a", "seed": 0, "n_answers": 10, "more_answers": 10.0},  # 20 came: ×2
               {"teacher": "t", "arm": "a", "seed": 0, "n_answers": 20, "more_answers": 40.0},  # 10 came: ×0.25
               {"teacher": "t", "arm": "a", "seed": 0, "n_answers": 25, "more_answers": 5.0},  # 5 came: ×1
               {"teacher": "t", "arm": "a", "seed": 0, "n_answers": 30, "more_answers": 0.0},  # the stop: no claim
               {"teacher": "t", "arm": "a", "seed": 1, "n_answers": 10, "more_answers": 10.0}]  # budget: no count
    median, within, n = more_answers_check(stops, answers)
    assert (median, within, n) == (1.0, 2 / 3, 3)
    assert more_answers_check(stops[1:], answers)[2] == 0
