"""The answering page as a person meets it (headless Chromium): a phone and a laptop screen, the answer bar, can't
tell, the instructions card, the busy indicator; screenshots of each state for the README."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from browsing import ARTIFACTS, CHROMIUM, answer_lines, open_page, serving, shown, wait_answered, wait_shown

pytestmark = [pytest.mark.browser,
              pytest.mark.skipif(not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM}")]

PHONE = {"width": 390, "height": 844}
LAPTOP = {"width": 1280, "height": 800}

RECT = """(sel) => { const e = document.querySelector(sel); if (!e || !e.offsetParent) return null;
  const r = e.getBoundingClientRect(); return {top: r.top, bottom: r.bottom, left: r.left, right: r.right}; }"""


def rect(page, sel: str) -> dict | None:
    return page.evaluate(RECT, sel)


def in_view(page, sel: str, viewport: dict) -> bool:
    r = rect(page, sel)
    return r is not None and r["top"] >= 0 and r["left"] >= 0 and r["bottom"] <= viewport["height"] + 0.5 \
        and r["right"] <= viewport["width"] + 0.5


def overlaps(a: dict, b: dict) -> bool:
    return a["left"] < b["right"] and b["left"] < a["right"] and a["top"] < b["bottom"] and b["top"] < a["bottom"]


def shot(page, name: str, selector: str | None = None) -> None:
    ARTIFACTS.mkdir(exist_ok=True)
    (page.locator(selector) if selector else page).screenshot(path=str(ARTIFACTS / f"{name}.png"))


def test_phone_has_no_sideways_scroll_and_keeps_both_drives_and_answers_in_view(browser, new_study):
    run_dir = new_study(n_queries=6, stop_at=0.95)
    with serving(run_dir) as server:
        page = open_page(browser, server.url, viewport=PHONE)
        wait_shown(page)
        assert page.evaluate("document.documentElement.scrollWidth") <= PHONE["width"]
        assert rect(page, "header")["bottom"] <= 60
        for side in "ab":  # both drives' top-down clips in the first screen
            view = rect(page, f"#traj-{side} canvas.topdown")
            assert view is not None and view["bottom"] <= PHONE["height"] and view["right"] <= PHONE["width"]
        for y in (0, 250, 600):  # while the clips play and the person scrolls through the facts
            page.evaluate(f"window.scrollTo(0, {y})")
            page.wait_for_timeout(50)
            for button in ("#answer-a", "#answer-b", "#answer-skip"):
                assert in_view(page, button, PHONE), (button, y, rect(page, button))
        page.evaluate("window.scrollTo(0, 0)")
        shot(page, "page-query-phone")
        page.click("#answer-a")
        wait_answered(page, 1)
        assert page.locator("#person-line").is_hidden() and page.locator("#attention-line").is_hidden()  # fixed
        shot(page, "page-trust-phone", "#trust")
        page.close()


def test_laptop_feature_values_open_keep_the_answers_in_view_and_notices_off_the_chart(browser, new_study):
    run_dir = new_study(n_queries=6, stop_at=0.95)
    with serving(run_dir) as server:
        page = open_page(browser, server.url, viewport=LAPTOP)
        wait_shown(page)
        for d in page.locator("details.features").all():
            d.locator("summary").click()
        for button in ("#answer-a", "#answer-b", "#answer-skip"):
            assert in_view(page, button, LAPTOP), button
        shot(page, "page-query-laptop")
        page.keyboard.press("b")
        wait_answered(page, 1)
        wait_shown(page)
        page.wait_for_function("!document.querySelector('#message').hidden")
        assert "Recorded" in page.locator("#message").inner_text()
        page.evaluate("document.querySelector('.estimate').scrollIntoView({block: 'center'})")
        message, chart, trust = rect(page, "#message"), rect(page, ".estimate"), rect(page, "#trust")
        assert message is not None and not overlaps(message, chart) and not overlaps(message, trust)
        for _ in range(2):
            page.keyboard.press("a")
            wait_answered(page, int(page.evaluate("document.body.dataset.answered")) + 1)
            wait_shown(page)
        shot(page, "page-trust-laptop", "footer")
        page.close()


@pytest.mark.parametrize("key", ["a", "b"])  # one of them chooses the check's worse drive: the warning
def test_the_estimate_panel_words_the_inferred_person_model(browser, new_study, key):
    run_dir = new_study(n_queries=3, person_model="inferred", check_every=1)  # the first query is a check
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        wait_shown(page)
        assert page.locator("#person-line").is_hidden()  # before an answer: only the prior would speak
        page.keyboard.press(key)
        wait_answered(page, 1)
        line = page.locator("#person-line")
        assert line.is_visible() and line.inner_text().startswith(("Answers were", "How consistent the answers are"))
        assert "β ≈" in line.inner_text()
        assert line.inner_text() == page.evaluate("window.prefnav.state.estimate.person.line")
        checks = page.evaluate("window.prefnav.state.estimate.attention_checks")
        assert checks["asked"] >= 1 and checks["answered"] == 1 and checks["passed"] + checks["failed"] == 1
        attention = page.locator("#attention-line")
        assert attention.is_visible() and attention.inner_text() == f"attention checks: {checks['passed']} of 1 passed"
        warned = "warning" in (attention.get_attribute("class") or "")
        assert warned == (checks["failed"] == 1)  # a failed check is shown as a warning
        page.close()


def test_cant_tell_skips_the_pair_for_good_and_undo_brings_it_back(browser, new_study):
    run_dir = new_study(n_queries=4)
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        wait_shown(page)
        first = shown(page)
        page.keyboard.press("c")
        page.wait_for_function("window.prefnav.state.n_skipped === 1 && !window.prefnav.busy")
        wait_shown(page)
        second = shown(page)
        assert {second["a"], second["b"]} != {first["a"], first["b"]}
        assert page.evaluate("window.prefnav.state.n_answered") == 0
        rec = answer_lines(run_dir)[-1]
        assert rec["type"] == "skip" and rec["query_id"] == first["id"] and rec["seconds"] > 0
        assert "not be asked again" in page.locator("#message").inner_text()
        page.keyboard.press("u")
        page.wait_for_function("window.prefnav.state.n_skipped === 0 && !window.prefnav.busy")
        assert shown(page) == first
        page.close()


def test_instructions_card_comes_first_answers_nothing_and_is_remembered(browser, new_study):
    run_dir = new_study(n_queries=3, instructions_seen=False)
    with serving(run_dir) as server:
        page = open_page(browser, server.url, viewport=PHONE)
        assert page.locator("#instructions").is_visible() and not page.locator("#study").is_visible()
        assert page.evaluate("document.documentElement.scrollWidth") <= PHONE["width"]
        shot(page, "page-instructions-phone")
        page.keyboard.press("a")  # no answer while the card is up
        page.wait_for_timeout(200)
        assert answer_lines(run_dir) == []
        page.click("#instructions-ok")
        wait_shown(page)
        assert page.locator("#study").is_visible() and not page.locator("#instructions").is_visible()
        page.wait_for_function("fetch('api/state').then(r => r.json()).then(s => s.instructions_seen)")
        page.reload()
        page.wait_for_function("window.prefnav && window.prefnav.ready")
        assert not page.locator("#instructions").is_visible()  # remembered for the study, in its run folder
        page.close()
    assert (run_dir / "page.json").is_file()


def test_a_slow_answer_shows_the_busy_indicator(browser, new_study):
    run_dir = new_study(n_queries=3)
    with serving(run_dir) as server:
        study = server.app.state.study
        answer = study.answer

        def slow_answer(body, participant=None):
            time.sleep(0.8)
            return answer(body, participant)

        study.answer = slow_answer
        page = open_page(browser, server.url)
        wait_shown(page)
        page.keyboard.press("a")
        page.wait_for_function("!document.querySelector('#busy').hidden", timeout=5_000)
        wait_answered(page, 1)
        assert page.locator("#busy").is_hidden() and page.evaluate("window.prefnav.busyShown") == 1
        study.answer = answer
        wait_shown(page)
        page.keyboard.press("b")
        wait_answered(page, 2)
        assert page.evaluate("window.prefnav.busyShown") == 1  # a fast answer shows nothing
        page.close()


@pytest.mark.parametrize("viewport, name", [(LAPTOP, "laptop"), (PHONE, "phone")])
def test_done_page_screenshots(browser, new_study, viewport, name):
    run_dir = new_study(n_queries=10, stop_at=0.01)  # one answer determines the weights this well
    with serving(run_dir) as server:
        page = open_page(browser, server.url, viewport=viewport)
        wait_shown(page)
        page.keyboard.press("a")
        wait_answered(page, 1)
        assert page.locator("#done").is_visible() and page.locator("#continue").is_visible()
        assert page.evaluate("document.documentElement.scrollWidth") <= viewport["width"]
        shot(page, f"page-done-{name}")
        page.close()
