"""A study of several people in headless Chromium: three participants, each in a browser context of their own (no
shared cookies), answer at their own links at the same time; then the researcher's link opens the researcher's page,
whose table shows everyone's answers. A participant's link cannot open the researcher's page."""

from __future__ import annotations

from pathlib import Path

import pytest
from browsing import CHROMIUM, answer_lines
from ui_sets import TOKEN, make_session

from prefnav import participants
from prefnav.ui.app import PARTICIPANTS_ONLY, start_server

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    ),
]

NAMES = ("ana", "ben", "cy")
EACH = 2  # answers per participant
# the page shows the query after the participant's k-th answer: their own count, drives loaded, no request in flight
SHOWN_AFTER = ("(p => p.ready && p.state && p.state.n_answered_by_you === %d && p.shownQuery !== null && !p.busy)"
               "(window.prefnav)")
ROWS = "[...document.querySelectorAll('#people tbody tr')].map(r => [r.dataset.name, r.cells[1].textContent])"


def _open(context, url: str, errors: list[str]):
    page = context.new_page()
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.goto(url)
    return page


def test_three_participants_answer_at_once_and_the_researcher_sees_them(browser, tmp_path):
    run = tmp_path / "run"
    session = make_session(run, n_queries=9, person_model="inferred", belief="reference",
                           ref_proposals=20_000)
    people = participants.invite(run, list(NAMES))
    server = start_server(session, token=TOKEN, run_dir=run)
    base = f"http://127.0.0.1:{server.port}"
    errors: list[str] = []
    # a context per person (they share no cookies), and the researcher's
    contexts = [browser.new_context(viewport={"width": 1360, "height": 1000}) for _ in range(len(people) + 1)]
    try:
        # all three open their links at once (goto waits for the load only; the pages fetch their states in parallel)
        pages = [_open(ctx, f"{base}/?token={p.token}", errors) for ctx, p in zip(contexts, people, strict=False)]
        for page in pages:
            page.wait_for_function("window.prefnav && window.prefnav.ready", timeout=30_000)
            if page.locator("#instructions-ok").is_visible():  # a participant's first visit shows the card
                page.click("#instructions-ok")
        for page in pages:
            page.wait_for_function(SHOWN_AFTER % 0, timeout=30_000)

        seen: list[set[int]] = [set() for _ in people]  # every query id each page showed
        for k in range(EACH):
            states = [page.evaluate("window.prefnav.state") for page in pages]
            shown_now = [page.evaluate("window.prefnav.shownQuery") for page in pages]
            assert [st["participant"] for st in states] == list(NAMES)  # each page is its own person's
            assert [st["query"]["id"] for st in states] == shown_now
            assert len(set(shown_now)) == len(pages), f"two pages show the same query at once: {shown_now}"
            for s, qid in zip(seen, shown_now, strict=True):
                s.add(qid)
            # click in each page in turn without waiting for the answers: three answers in flight together
            for i, page in enumerate(pages):
                page.click("#answer-a" if (i + k) % 2 == 0 else "#answer-b")
            for page in pages:
                page.wait_for_function(SHOWN_AFTER % (k + 1), timeout=60_000)
        final = [page.evaluate("window.prefnav.shownQuery") for page in pages]
        assert len(set(final)) == len(pages)
        for s, qid in zip(seen, final, strict=True):
            s.add(qid)
        assert all(not (a & b) for i, a in enumerate(seen) for b in seen[i + 1:]), seen  # no query on two pages
        assert [page.evaluate("window.prefnav.state.participant") for page in pages] == list(NAMES)
        messages = [page.evaluate("(m => m.hidden ? '' : m.className + ': ' + m.textContent)"
                                  "(document.querySelector('#message'))") for page in pages]
        assert not any(m.startswith("error") for m in messages), messages

        recs = [r for r in answer_lines(run) if r["type"] == "answer"]
        assert sorted(r["participant"] for r in recs) == sorted(NAMES * EACH)
        for name, s in zip(NAMES, seen, strict=True):
            mine = [r for r in recs if r["participant"] == name]
            assert len(mine) == EACH and {r["query_id"] for r in mine} <= s  # the queries their page showed
        assert len({r["query_id"] for r in recs}) == len(recs)

        # the researcher's link: redirected to their page, whose table shows everyone with their answers
        researcher = _open(contexts[-1], f"{base}/?token={TOKEN}", errors)
        assert researcher.url == f"{base}/researcher?token={TOKEN}"
        want = sorted([name, str(EACH)] for name in NAMES)
        researcher.wait_for_function(f"want => JSON.stringify({ROWS}.sort()) === JSON.stringify(want)", arg=want,
                                     timeout=30_000)
        assert sorted(researcher.evaluate(ROWS)) == want
        status = researcher.evaluate("window.prefnavResearcher.status")
        assert status["n_answered"] == len(NAMES) * EACH
        assert {p["name"]: p["n_answered"] for p in status["participants"]} == dict.fromkeys(NAMES, EACH)
        assert researcher.locator("#line").inner_text() == status["line"]

        # a participant's link is no researcher's: the page and its status are refused
        page = pages[0]
        refused = page.evaluate("token => fetch('api/researcher', {headers: {'X-Prefnav-Token': token}})"
                                ".then(async r => [r.status, (await r.json()).detail])", people[0].token)
        assert refused == [403, PARTICIPANTS_ONLY]
        response = page.goto(f"{base}/researcher?token={people[0].token}")
        assert response.status == 403 and PARTICIPANTS_ONLY in page.content()
        assert page.locator("#people").count() == 0  # no table: nothing of the others' is shown
        assert errors == []
    finally:
        for ctx in contexts:
            ctx.close()
        server.stop()
        session.close()
