import json

from prefnav.cli import main


def test_bench_rl_smoke(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "rl", "--preset", "smoke", "--decisions", "20", "--steps", "120", "--out", str(out)]) == 0
    assert "response_time" in capsys.readouterr().out
    result = json.loads(out.read_text())
    for key in ("sac_response_time_s", "drlndt_response_time_s", "sac_steps_per_s", "drlndt_steps_per_s"):
        assert result[key] > 0
