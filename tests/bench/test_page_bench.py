"""`prefnav bench page`: a smoke run in headless Chromium writes its figures."""

import json
from pathlib import Path

import pytest

from prefnav.cli import main

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not Path("/usr/bin/chromium").exists(), reason="no Chromium at /usr/bin/chromium")]


@pytest.mark.slow  # ≈ 13 s (two studies rendered and answered in Chromium); test_browser covers the page by default
def test_bench_page_smoke(tmp_path, capsys):
    pytest.importorskip("playwright.sync_api")
    out = tmp_path / "bench"
    assert main(["bench", "page", "--preset", "smoke", "--answers", "2", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for arm in ("strict", "weak"):
        assert summary[arm]["n"] == 2 and summary[arm]["median_ms"] > 0
        assert summary[arm]["median_request_ms"] <= summary[arm]["median_ms"]
    assert summary["weak"]["weak"] is True and summary["strict"]["weak"] is False
    assert len((out / "timings.csv").read_text().splitlines()) == 1 + 4
    assert "weak / strict median" in capsys.readouterr().out
    assert main(["bench", "page", "--preset", "smoke", "--out", str(out)]) == 2  # never into a used folder
