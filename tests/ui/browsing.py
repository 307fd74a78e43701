"""Helpers for the browser tests: serve a study in-process, open it in a page, wait for answers."""

from __future__ import annotations

import json
from contextlib import contextmanager
from pathlib import Path

from prefnav.session import PreferenceSession
from prefnav.ui.app import start_server

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
                 "--no-first-run"]
ARTIFACTS = Path(__file__).parent / "artifacts"


@contextmanager
def serving(run_dir: Path):
    server = start_server(PreferenceSession.open(run_dir), "127.0.0.1", 0, run_dir=run_dir)
    try:
        yield server
    finally:
        server.stop()


def open_page(browser, url: str, errors: list | None = None, viewport: dict | None = None):
    page = browser.new_page(viewport=viewport or {"width": 1360, "height": 1000})
    page.on("pageerror", lambda e: (errors if errors is not None else []).append(str(e)))
    page.goto(url)
    page.wait_for_function("window.prefnav && window.prefnav.ready")
    return page


def wait_answered(page, n: int) -> None:
    page.wait_for_function(f"document.body.dataset.answered === '{n}'", timeout=30_000)


def wait_shown(page) -> None:
    """Until the current query's drives are loaded and playing (answers are taken from then on)."""
    page.wait_for_function("!window.prefnav.busy && window.prefnav.shownQuery !== null", timeout=30_000)


def shown(page) -> dict | None:
    q = page.evaluate("window.prefnav.state.query")
    return None if q is None else {k: q[k] for k in ("id", "a", "b")}


def answer_lines(run_dir: Path) -> list[dict]:
    p = run_dir / "answers.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []
