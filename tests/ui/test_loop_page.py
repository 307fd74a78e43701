"""A person answers a closed loop in headless Chromium: the page asks on while a round's policy trains, says so,
and the round's drives join the pool it asks about."""

from __future__ import annotations

import json
import threading
import time

from browsing import open_page

from prefnav.closed_loop import LoopConfig, open_loop_study, run_loop

TINY = LoopConfig(rounds=1, first_answers=3, answers_per_round=2, max_answers_per_round=3, drives=2, sample_policies=0,
                  train_preset="smoke", round_steps=150, final_steps=150, eval_episodes=2, pool_size=8, n_samples=200,
                  backend="sb3")


def test_a_person_answers_a_closed_loop_in_the_page(browser, tmp_path):
    from prefnav.ui.address import start_study_server
    from prefnav.ui.loop_person import PagePerson

    out = tmp_path / "loop"
    session, _ = open_loop_study(out, TINY, "navigator", user="web")
    server, _ = start_study_server(session, "127.0.0.1", None, out / "study")
    outcome: dict = {}
    person, told = PagePerson(server, poll_s=0.1), []
    tell = person.notify

    def telling(text: str, busy: bool, over: bool = False) -> None:  # everything the loop told the page
        told.append(text)
        tell(text, busy, over)

    person.notify = telling

    def loop() -> None:
        try:
            outcome["result"] = run_loop(out, TINY, "navigator", person=person, session=session)
        except BaseException as exc:  # reported by the test below
            outcome["error"] = exc

    worker = threading.Thread(target=loop, daemon=True)
    worker.start()
    errors: list[str] = []
    notices, asked, pool_sizes, new_media = set(), [], set(), []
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
            pool_sizes.add(st["n_trajectories"])
            if st["n_trajectories"] > 8 and not new_media:  # the page gets a new drive's media like any other's
                new_media.append(page.evaluate("fetch('api/media/8').then(r => r.status)"))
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
    assert any("is training" in t for t in told) and any("joined the pool" in t for t in told)
    assert notices and notices <= set(told)  # and the page showed what it was told, in its banner
    # the round's drives joined the pool the page asks from (which pairs it asks is the optimizer's: whether they
    # are new depends on how many answers the person gave while the policy trained; tests/test_session_pool.py
    # checks that grown pools are asked about)
    assert pool_sizes == {8, 10} and new_media == [200]
    assert len(asked) == result["answers"]
    assert result["answers"] >= TINY.total_answers and result["pool"] == 8 + TINY.drives
    assert json.loads((out / "study" / "study.json").read_text())["user"] == "web"
    rounds = (out / "rounds.jsonl").read_text().splitlines()
    assert len(rounds) == 1 and json.loads(rounds[0])["line"].startswith("round 1:")
    assert not errors
