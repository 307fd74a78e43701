import json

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
