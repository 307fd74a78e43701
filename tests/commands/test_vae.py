from prefnav.cli import main


def test_vae_command_smoke(tmp_path, capsys):
    out = tmp_path / "vae"
    assert main(["vae", "--preset", "smoke", "--out", str(out), "--frames", "48"]) == 0
    assert "validation loss" in capsys.readouterr().out
    assert (out / "vae.pt").is_file() and (out / "recon.png").is_file() and (out / "metrics.json").is_file()
    assert main(["vae", "--preset", "smoke", "--out", str(out)]) == 2  # exists without --force
    assert "--force" in capsys.readouterr().err
