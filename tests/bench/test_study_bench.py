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
