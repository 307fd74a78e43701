import json

import pytest

from prefnav.cli import main


def test_bench_rl_smoke(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "rl", "--preset", "smoke", "--decisions", "20", "--steps", "40", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "response_time" in printed and "sbx/sb3" in printed
    result = json.loads(out.read_text())
    for key in ("sac_response_time_s", "drlndt_response_time_s", "sac_sb3_steps_per_cpu_s", "sac_sbx_steps_per_cpu_s",
                "drlndt_sb3_steps_per_cpu_s", "drlndt_sbx_steps_per_cpu_s", "sac_sbx_over_sb3", "drlndt_sbx_over_sb3"):
        assert result[key] > 0


@pytest.mark.slow
def test_bench_rl_times_a_wider_drlndt_beside_the_presets(tmp_path, capsys):
    out = tmp_path / "bench.json"
    # cpu-town: the training sizes of a preset that relabels goals (its models need the state's goal layout)
    assert main(["bench", "rl", "--preset", "smoke", "--decisions", "5", "--steps", "20", "--transformer", "2,16,32",
                 "--throughput-preset", "cpu-town", "--repeats", "1", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "DRLNDT 2x16x32" in printed and "the wider DRLNDT against the preset's" in printed
    result = json.loads(out.read_text())
    assert result["drlndt_wide_transformer"] == [2, 16, 32]
    for backend in ("sb3", "sbx"):
        wide, base = result[f"drlndt_wide_{backend}_steps_per_cpu_s"], result[f"drlndt_{backend}_steps_per_cpu_s"]
        assert result[f"drlndt_wide_over_drlndt_{backend}"] == round(wide / base, 2)
    with pytest.raises(SystemExit) as bad:
        main(["bench", "rl", "--preset", "smoke", "--transformer", "2,16"])
    assert bad.value.code == 2 and "three integers" in capsys.readouterr().err
