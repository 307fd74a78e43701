"""End-to-end tests of `prefnav serve` in headless Chromium (Playwright): a study, reloads, restarts, tabs.

The round-trip figure (click to the next query painted, browser-measured) is printed by test_round_trip_median
and written to tests/ui/artifacts/roundtrip.json together with screenshots of the page.
"""

from __future__ import annotations

import json
import os
import statistics
from pathlib import Path

import numpy as np
import pytest
from browsing import ARTIFACTS, CHROMIUM, answer_lines, open_page, serving, shown, wait_answered, wait_shown
from ui_sets import make_session, speed_set

from prefnav.session import PreferenceSession

MESSAGE_HAS = "(m => !m.hidden && m.innerText.includes('%s'))(document.querySelector('#message'))"
DOCS_SHOT = Path(__file__).parents[2] / "docs" / "serve-screenshot.png"

pytestmark = [
    pytest.mark.browser,
    pytest.mark.skipif(
        not Path(CHROMIUM).exists(), reason=f"no Chromium at {CHROMIUM} (apt-get install chromium)"
    ),
]


def answer_records(run_dir: Path) -> list[tuple]:
    return [(r["type"], r["query_id"], r.get("answer")) for r in answer_lines(run_dir)]


def test_study_by_clicks_keys_and_undo(browser, new_study):
    run_dir = new_study(weak=True, n_queries=5)
    errors: list[str] = []
    with serving(run_dir) as server:
        page = open_page(browser, server.url, errors)
        assert page.locator("#answer-same").is_visible()
        assert page.locator("#progress-text").inner_text() == "Query 1 of 5"
        assert (
            page.locator("#traj-a canvas.topdown").is_visible()
            and page.locator("#traj-b canvas.camera").is_visible()
        )
        assert "Reached goal" in page.locator("#traj-a .summary").inner_text()
        page.wait_for_timeout(1200)  # let both drives play a little for the screenshot
        ARTIFACTS.mkdir(exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "serve-query.png"), full_page=True)
        if os.environ.get("PREFNAV_UPDATE_SCREENSHOT"):
            page.screenshot(path=str(DOCS_SHOT), full_page=True)
        q = [shown(page)]

        page.click("#answer-a")  # q0: A by click
        wait_answered(page, 1)
        q.append(shown(page))
        assert page.locator("#progress-text").inner_text() == "Query 2 of 5"
        page.keyboard.press("ArrowRight")  # q1: B
        wait_answered(page, 2)
        page.click("#undo")  # take it back: q1 again
        wait_answered(page, 1)
        assert shown(page) == q[1]
        page.keyboard.press("b")  # q1: B
        wait_answered(page, 2)
        q.append(shown(page))
        page.keyboard.press("=")  # q2: about the same
        wait_answered(page, 3)
        page.keyboard.press("u")  # undo by key
        wait_answered(page, 2)
        assert shown(page) == q[2]
        page.keyboard.press("s")  # q2: about the same
        wait_answered(page, 3)
        q.append(shown(page))
        page.keyboard.press("a")  # q3: A
        wait_answered(page, 4)
        q.append(shown(page))
        page.keyboard.press("Backspace")  # undo q3
        wait_answered(page, 3)
        assert shown(page) == q[3]
        page.keyboard.press("ArrowLeft")  # q3: A
        wait_answered(page, 4)
        assert shown(page) == q[4]
        page.click("#answer-same")  # q4: about the same -> done
        wait_answered(page, 5)

        assert page.locator("#done").is_visible() and not page.locator("#study").is_visible()
        assert page.locator("#chart-title").inner_text() == "Final weights"
        assert page.locator("#progress-text").inner_text() == "All 5 queries answered"
        page.screenshot(path=str(ARTIFACTS / "serve-done.png"), full_page=True)
        with page.expect_download() as dl:
            page.click("#download")
        downloaded = json.loads(Path(dl.value.path()).read_text())
        page.close()

    ids = [x["id"] for x in q]
    assert answer_records(run_dir) == [
        ("answer", ids[0], 1),
        ("answer", ids[1], -1),
        ("undo", ids[1], None),
        ("answer", ids[1], -1),
        ("answer", ids[2], 0),
        ("undo", ids[2], None),
        ("answer", ids[2], 0),
        ("answer", ids[3], 1),
        ("undo", ids[3], None),
        ("answer", ids[3], 1),
        ("answer", ids[4], 0),
    ]
    resumed = PreferenceSession.open(run_dir)
    assert [(qq.id, a) for qq, a in resumed.answers] == list(zip(ids, [1, -1, 0, 1, 0], strict=True))
    assert [(qq.a, qq.b) for qq, _ in resumed.answers] == [(x["a"], x["b"]) for x in q]
    weights = json.loads((run_dir / "weights.json").read_text())
    assert weights["n_answers"] == 5 and weights["complete"] is True
    assert downloaded["w_scaled"] == pytest.approx(weights["w_scaled"])
    assert downloaded["w_raw"] == pytest.approx(resumed.estimate().w_raw.tolist())
    assert errors == []


def test_reload_and_restart_resume_the_same_query(browser, new_study):
    run_dir = new_study(n_queries=4)
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        assert not page.locator("#answer-same").is_visible()
        q0 = shown(page)
        page.click("#answer-a")
        wait_answered(page, 1)
        q1 = shown(page)
        page.reload()
        page.wait_for_function("window.prefnav && window.prefnav.ready")
        assert page.evaluate("window.prefnav.state.n_answered") == 1 and shown(page) == q1
        page.click("#answer-b")
        wait_answered(page, 2)
        q2 = shown(page)
        old_url = server.url
    # the server is gone: the page says so and nothing is recorded
    page.click("#answer-a")
    page.wait_for_function(MESSAGE_HAS % "did not answer")
    page.close()
    assert answer_records(run_dir) == [("answer", q0["id"], 1), ("answer", q1["id"], -1)]

    with serving(run_dir) as server:  # a fresh server on the same folder: same pending query, new token
        assert server.url != old_url
        page = open_page(browser, server.url)
        assert page.evaluate("window.prefnav.state.n_answered") == 2 and shown(page) == q2
        assert page.locator("#progress-text").inner_text() == "Query 3 of 4"
        page.keyboard.press("ArrowLeft")
        wait_answered(page, 3)
        q3 = shown(page)
        page.keyboard.press("ArrowRight")
        wait_answered(page, 4)
        assert page.locator("#done").is_visible()
        page.close()
    assert answer_records(run_dir) == [
        ("answer", q0["id"], 1),
        ("answer", q1["id"], -1),
        ("answer", q2["id"], 1),
        ("answer", q3["id"], -1),
    ]
    assert json.loads((run_dir / "weights.json").read_text())["n_answers"] == 4


def test_two_tabs_the_second_answer_to_a_query_is_refused(browser, new_study):
    run_dir = new_study(n_queries=4)
    with serving(run_dir) as server:
        tab1, tab2 = open_page(browser, server.url), open_page(browser, server.url)
        q0 = shown(tab1)
        assert shown(tab2) == q0
        tab1.click("#answer-a")
        wait_answered(tab1, 1)
        tab2.click("#answer-b")  # the same query, from the other tab
        tab2.wait_for_function(MESSAGE_HAS % "This tab is out of date")
        wait_answered(tab2, 1)  # it reloaded the state: now on the next query
        q1 = shown(tab2)
        assert q1 == shown(tab1) and q1["id"] != q0["id"]
        assert answer_records(run_dir) == [("answer", q0["id"], 1)]
        tab2.keyboard.press("b")
        wait_answered(tab2, 2)
        tab1.keyboard.press("a")  # tab1 still shows q1
        tab1.wait_for_function(MESSAGE_HAS % "This tab is out of date")
        wait_answered(tab1, 2)
        # an undo from a tab that has not caught up is refused too
        tab2.keyboard.press("a")
        wait_answered(tab2, 3)
        tab1.click("#undo")
        tab1.wait_for_function(MESSAGE_HAS % "This tab is out of date")
        tab1.close()
        tab2.close()
    assert [r[1:] for r in answer_records(run_dir)] == [(q0["id"], 1), (q1["id"], -1), (q1["id"] + 1, 1)]


def test_page_without_the_token_cannot_answer(browser, new_study):
    run_dir = new_study(n_queries=4)
    with serving(run_dir) as server:
        bare = server.url.split("?")[0]
        page = browser.new_page()  # a browser that never had the link: every route is refused, the page included
        response = page.goto(bare)
        assert response.status == 403 and "token" in page.content()
        page.close()
        page = open_page(browser, server.url)  # the link sets the reads cookie: the bare address then shows the
        page.goto(bare)  # study, but without the token in the address it cannot answer
        page.wait_for_function("window.prefnav && window.prefnav.ready")
        assert page.locator("#token-warning").is_visible()
        page.click("#answer-a")
        page.wait_for_function(MESSAGE_HAS % "token")
        assert page.evaluate("window.prefnav.state.n_answered") == 0
        page.close()
    assert answer_records(run_dir) == []


def test_round_trip_median(browser, new_study):
    """Answer a 10-query study by keys, media warm (as after watching a clip); print the median."""
    run_dir = new_study(n_queries=10)
    with serving(run_dir) as server:
        assert server.app.state.study.media.wait_warm(30)
        page = open_page(browser, server.url)
        page.wait_for_timeout(500)  # let the page's prefetch go through the set
        for k in range(10):
            page.keyboard.press("a" if k % 3 else "b")
            wait_answered(page, k + 1)
        timings = page.evaluate("window.prefnav.timings")
        split = page.evaluate("window.prefnav.breakdown")
        page.close()
    assert len(timings) == 10
    median = statistics.median(timings)
    report = {
        "n": len(timings),
        "median_ms": round(median, 1),
        "min_ms": round(min(timings), 1),
        "max_ms": round(max(timings), 1),
        "timings_ms": [round(t, 1) for t in timings],
        "median_server_ms": round(statistics.median(b["server_ms"] for b in split), 1),
        "median_display_ms": round(statistics.median(b["display_ms"] for b in split), 1),
    }
    ARTIFACTS.mkdir(exist_ok=True)
    (ARTIFACTS / "roundtrip.json").write_text(json.dumps(report, indent=2) + "\n")
    print(
        f"\nanswer-to-next-query round trip (browser, headless Chromium): median {median:.0f} ms "
        f"over {len(timings)} answers (min {min(timings):.0f}, max {max(timings):.0f}; median request "
        f"{report['median_server_ms']:.0f} ms, images + paint {report['median_display_ms']:.0f} ms)"
    )
    logged = [json.loads(line) for line in (run_dir / "ui_timings.jsonl").read_text().splitlines()]
    assert (
        len(logged) >= 9
    )  # the page reports each round trip to the server (the last may still be in flight)
    assert median < 3000


def test_measured_seconds_are_recorded_beside_the_answers(browser, new_study):
    run_dir = new_study(n_queries=3)
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        page.wait_for_timeout(1500)  # the person watches for 1.5 s, then answers
        page.click("#answer-a")
        wait_answered(page, 1)
        page.keyboard.press("b")  # at once
        wait_answered(page, 2)
        page.click("#undo")  # the query shows again: its clock starts again
        wait_answered(page, 1)
        page.wait_for_timeout(700)
        page.keyboard.press("a")
        wait_answered(page, 2)
        page.close()
    answers = [r for r in answer_lines(run_dir) if r["type"] == "answer"]
    assert len(answers) == 3 and all(isinstance(r.get("seconds"), float | int) for r in answers)
    first, quick, again = (r["seconds"] for r in answers)
    assert 1.5 <= first < 10 and 0 <= quick < first and 0.7 <= again < 10
    detail = PreferenceSession.open(run_dir).human_seconds()
    assert detail["n_measured"] == 2 and detail["measured_s"] == pytest.approx(first + again, abs=0.01)


STILL, MOVING = 0.0, 8.0  # m/s: standing still, and 29 km/h (above the 5 km/h crawl speed)
PAIRS = {  # per-step speeds of two drives (0.1 s steps), each drive's crawl_s, and whether the page fast-forwards
    "both_still": ([STILL] * 160, [STILL] * 120, [[[0.0, 16.0]], [[0.0, 12.0]]], True),
    "one_stops_later": ([STILL] * 80, [MOVING] * 40 + [STILL] * 40, [[[0.0, 8.0]], [[4.0, 8.0]]], True),
    "both_moving": ([MOVING] * 40, [MOVING] * 30, [[], []], False),
}


@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) if n == "one_stops_later" else n
                                  for n in PAIRS])
def test_player_fast_forwards_as_the_time_model_says(browser, tmp_path, name):
    """The clock runs fast_forward × faster while every drive crawls or has ended, and says so: the clip
    takes the time model's watching time (modelled seconds − decision seconds at the page's default 2×)."""
    v0, v1, crawl_s, fast = PAIRS[name]
    run_dir = tmp_path / name
    session = make_session(run_dir, speed_set([np.array(v0), np.array(v1)]), n_queries=1)
    model = session.time_model
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        st = page.evaluate("window.prefnav.state")
        if fast:
            # the fast-forwarded stretch lasts ≈ 1 s, so it may be over before this looks: the player records that
            # it showed the notice (ffShown); its text stays in the element
            page.wait_for_function("window.prefnav.player.ffShown", timeout=15_000)
            assert "both cars stand still or crawl" in page.locator("#fast-forward").inner_text()
            if name == "both_still":
                ARTIFACTS.mkdir(exist_ok=True)
                page.screenshot(path=str(ARTIFACTS / "serve-fast-forward.png"))
        page.wait_for_function("window.prefnav.player.endedAt > 0", timeout=15_000)
        player = page.evaluate("(({start, endedAt, ffShown}) => ({start, endedAt, ffShown}))(window.prefnav.player)")
        clock = page.locator("#clock").inner_text()
        ff_hidden_at_end = page.locator("#fast-forward").is_hidden()
        page.close()
    q = st["query"]
    assert st["fast_forward"] == model.fast_forward
    by_index = {q["a"]: q["trajectories"][0], q["b"]: q["trajectories"][1]}
    assert [by_index[i]["media"]["crawl_s"] for i in (0, 1)] == crawl_s
    total = max(len(v0), len(v1)) * 0.1
    assert clock == f"{total:.1f} / {total:.1f} s" and ff_hidden_at_end
    wall = (player["endedAt"] - player["start"]) / 1000
    watch = q["modelled_seconds"] - model.decision_s
    assert player["ffShown"] is fast
    assert wall == pytest.approx(watch, abs=0.35)
    if fast:
        assert wall < 0.6 * total / 2  # much sooner than duration / speed
    else:
        assert wall == pytest.approx(total / 2, abs=0.35)


def test_progress_and_done_page_say_when_and_why_the_study_stops(browser, new_study):
    run_dir = new_study("budget", n_queries=2, stop_at=0.99)
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        assert page.locator("#progress-text").inner_text() == "Query 1 of up to 2"
        rule = page.locator("#trust-rule").inner_text()
        assert rule.startswith("The study stops once the weights are determined (expected cosine 0.")
        assert rule.endswith("reaches 0.99), or after 2 answers.")
        page.click("#answer-a")
        wait_answered(page, 1)
        page.click("#answer-b")
        wait_answered(page, 2)
        assert page.locator("#progress-text").inner_text() == "All 2 queries answered (the budget)"
        assert "the budget of this study" in page.locator("#done-text").inner_text()
        assert page.locator("#trust-rule").inner_text().startswith("The budget of 2 answers is spent")
        assert not page.locator("#continue").is_visible()  # nothing to go on with
        page.close()


def test_at_the_target_the_person_may_finish_or_go_on(browser, new_study):
    run_dir = new_study("target", n_queries=10, stop_at=0.01)  # any answer determines the weights this well
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        assert page.locator("#progress-text").inner_text() == "Query 1 of up to 10"
        page.keyboard.press("a")
        wait_answered(page, 1)
        assert page.locator("#done").is_visible()
        assert page.locator("#done-title").inner_text() == "Enough answers — thank you!"
        assert page.locator("#progress-text").inner_text() == "Done after 1 query: the weights are determined"
        assert "determined after 1 of up to 10 queries" in page.locator("#done-text").inner_text()
        assert page.locator("#trust-rule").inner_text().startswith("Enough: the weights are determined")
        assert json.loads((run_dir / "weights.json").read_text())["stopped_because"] == "target"
        page.click("#continue")
        wait_shown(page)
        assert "you chose to go on" in page.locator("#trust-rule").inner_text()
        assert page.locator("#finish-now").is_visible()
        page.keyboard.press("b")
        wait_answered(page, 2)
        assert not page.locator("#done").is_visible()  # the target no longer ends it
        page.click("#finish-now")
        page.wait_for_function("document.body.classList.contains('closed')")
        assert page.locator("#closed-text").is_visible() and str(run_dir) in page.locator("#closed-text").inner_text()
        assert not page.locator("#undo").is_visible() and not page.locator("#finish").is_visible()
        assert server.app.state.study.closed.is_set()
        page.close()
    w = json.loads((run_dir / "weights.json").read_text())
    assert w["stopped_because"] == "person" and w["n_answers"] == 2 and w["complete"] is True


def test_arrow_keys_on_the_timeline_move_it_and_never_answer(browser, new_study):
    run_dir = new_study(n_queries=3)
    with serving(run_dir) as server:
        page = open_page(browser, server.url)
        page.click("#scrub")
        before = page.eval_on_selector("#scrub", "e => Number(e.value)")
        for key in ("ArrowLeft", "ArrowRight", "ArrowRight", "ArrowRight"):
            page.keyboard.press(key)
        page.wait_for_timeout(1000)
        assert page.evaluate("prefnav.state.n_answered") == 0 and not answer_lines(run_dir)
        assert page.evaluate("document.activeElement.id") == "scrub"  # the slider keeps the focus and the keys
        assert page.eval_on_selector("#scrub", "e => Number(e.value)") != before  # the slider moved instead
        page.locator("#answer-a").focus()  # off the slider the keys answer again
        page.keyboard.press("a")
        wait_answered(page, 1)
        page.close()
    assert sum(r["type"] == "answer" for r in answer_lines(run_dir)) == 1
