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
