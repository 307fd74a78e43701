"""A person answers a closed loop in headless Chromium: the page asks on while a round's policy trains, says so,
and the round's drives join the pool it asks about."""

from __future__ import annotations

import json
import threading
import time

from browsing import open_page

from prefnav.closed_loop import LoopConfig, open_loop_study, run_loop

TINY = LoopConfig(rounds=1, first_answers=3, answers_per_round=2, drives=2, sample_policies=0, train_preset="smoke",
                  round_steps=150, final_steps=150, eval_episodes=2, pool_size=8, n_samples=200, backend="sb3")


def test_a_person_answers_a_closed_loop_in_the_page(browser, tmp_path):
    from prefnav.ui.address import start_study_server
    from prefnav.ui.loop_person import PagePerson

    out = tmp_path / "loop"
    session, _ = open_loop_study(out, TINY, "navigator", user="web")
    server, _ = start_study_server(session, "127.0.0.1", None, out / "study")
    outcome: dict = {}

    def loop() -> None:
        try:
            outcome["result"] = run_loop(out, TINY, "navigator", person=PagePerson(server, poll_s=0.1),
                                         session=session)
        except BaseException as exc:  # reported by the test below
            outcome["error"] = exc

    worker = threading.Thread(target=loop, daemon=True)
    worker.start()
    errors: list[str] = []
    notices, asked = set(), []
    try:
        page = open_page(browser, server.url, errors)
        deadline = time.monotonic() + 240
        while worker.is_alive() and time.monotonic() < deadline:
            st, banner = page.evaluate("[window.prefnav.state, document.querySelector('#loop-notice').textContent]")
            if page.locator("#instructions-ok").is_visible():  # a new study's first page
                page.click("#instructions-ok")
                page.wait_for_timeout(300)
                continue
            if st["notice"]:
                notices.add(st["notice"]["text"])
                assert banner == st["notice"]["text"]
            if st["query"] is not None and page.evaluate("window.prefnav.shownQuery") == st["query"]["id"]:
                asked.append((st["query"]["a"], st["query"]["b"]))
                page.click("#answer-a")
                page.wait_for_function(f"document.body.dataset.answered === '{st['n_answered'] + 1}'",
                                       timeout=30_000)
            else:  # a done page looks again by itself while the loop is busy: no reload here
                page.wait_for_timeout(200)
        worker.join(timeout=60)
    finally:
        server.stop()  # a loop still waiting for answers stops too
        worker.join(timeout=120)
        session.close()
    if "error" in outcome:
        raise outcome["error"]
    result = outcome["result"]
    assert any("is training" in t for t in notices) and any("joined the pool" in t for t in notices)
    assert any(a >= 8 or b >= 8 for a, b in asked)  # the policy's drives were asked about
    assert result["answers"] >= TINY.total_answers and result["pool"] == 8 + TINY.drives
    assert json.loads((out / "study" / "study.json").read_text())["user"] == "web"
    rounds = (out / "rounds.jsonl").read_text().splitlines()
    assert len(rounds) == 1 and json.loads(rounds[0])["line"].startswith("round 1:")
    assert not errors
