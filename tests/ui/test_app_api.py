"""API tests of the serve app (FastAPI TestClient, real sessions): what is accepted and what is refused."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient
from ui_sets import TOKEN, make_session

from prefnav.session import PreferenceSession
from prefnav.ui.app import create_app, reads_cookie

H = {"X-Prefnav-Token": TOKEN}
READS = dict([reads_cookie(TOKEN)])  # what the page's link sets: reads need the token too


def records(run_dir):
    p = run_dir / "answers.jsonl"
    return [json.loads(line) for line in p.read_text().splitlines()] if p.exists() else []


@pytest.fixture
def study(tmp_path):
    run_dir = tmp_path / "run"
    session = make_session(run_dir)
    app = create_app(session, TOKEN)
    with TestClient(app, cookies=READS) as client:
        yield client, session, run_dir
    app.state.study.media.stop()


def test_page_and_state(study):
    client, session, _ = study
    page = client.get("/")
    assert page.status_code == 200 and "Which drive do you prefer?" in page.text
    assert client.get("/static/app.js").status_code == 200
    st = client.get("/api/state").json()
    q = session.ask()
    assert st["query"]["id"] == q.id and (st["query"]["a"], st["query"]["b"]) == (q.a, q.b)
    assert st["n_answered"] == 0 and st["n_queries"] == 4 and st["done"] is False and st["weak"] is False
    assert st["estimate"]["names"] == list(session.trajset.feature_names)
    assert len(st["estimate"]["mean"]) == len(st["estimate"]["std"]) == 6
    a, b = st["query"]["trajectories"]
    assert a["index"] == q.a and b["index"] == q.b
    assert a["media"]["views"] == {}  # synthetic features: no animation
    assert set(a["summary"]["features"]) == set(session.trajset.feature_names)


@pytest.mark.parametrize("headers", [{}, {"X-Prefnav-Token": "wrong"}, {"X-Prefnav-Token": ""}])
def test_answer_and_undo_need_the_token(study, headers):
    client, _, run_dir = study
    qid = client.get("/api/state").json()["query"]["id"]
    r = client.post("/api/answer", json={"query_id": qid, "answer": 1}, headers=headers)
    assert r.status_code == 403 and "token" in r.json()["detail"]
    assert client.post("/api/undo", json={"query_id": qid}, headers=headers).status_code == 403
    assert (
        client.post("/api/timing", json={"query_id": qid, "roundtrip_ms": 5}, headers=headers).status_code
        == 403
    )
    assert records(run_dir) == []
    assert client.get("/api/state").json()["n_answered"] == 0


def test_bad_token_wins_over_bad_body(study):
    client, _, _ = study
    assert (
        client.post("/api/answer", json={"nonsense": True}, headers={"X-Prefnav-Token": "x"}).status_code
        == 403
    )


@pytest.mark.parametrize(
    "body",
    [
        {},
        {"query_id": 0},
        {"answer": 1},
        {"query_id": 0, "answer": 2},
        {"query_id": 0, "answer": "1"},
        {"query_id": "0", "answer": 1},
        {"query_id": 0, "answer": True},
        {"query_id": 0, "answer": 1.0},
        {"query_id": -1, "answer": 1},
        {"query_id": 0, "answer": 1, "extra": 1},
        [0, 1],
        None,
    ],
)
def test_malformed_answers_are_refused(study, body):
    client, _, run_dir = study
    r = client.post("/api/answer", json=body, headers=H)
    assert r.status_code == 422, r.text
    assert "malformed" in r.json()["detail"]
    assert records(run_dir) == []


def test_non_json_body_is_refused(study):
    client, _, run_dir = study
    r = client.post(
        "/api/answer",
        content=b"query_id=0&answer=1",
        headers={**H, "Content-Type": "application/x-www-form-urlencoded"},
    )
    assert r.status_code == 422
    r = client.post("/api/answer", content=b"{not json", headers={**H, "Content-Type": "application/json"})
    assert r.status_code == 422
    assert records(run_dir) == []


def test_about_the_same_only_in_weak_studies(study):
    client, _, run_dir = study
    qid = client.get("/api/state").json()["query"]["id"]
    r = client.post("/api/answer", json={"query_id": qid, "answer": 0}, headers=H)
    assert r.status_code == 422 and "not allowed" in r.json()["detail"]
    assert records(run_dir) == []


def test_stale_duplicate_and_unknown_answers_are_refused(study):
    client, session, run_dir = study
    q0 = client.get("/api/state").json()["query"]["id"]
    r = client.post("/api/answer", json={"query_id": q0, "answer": 1}, headers=H)
    assert r.status_code == 200
    st = r.json()
    assert st["n_answered"] == 1 and st["query"]["id"] != q0
    before = (run_dir / "answers.jsonl").read_bytes()
    for body in (
        {"query_id": q0, "answer": 1},
        {"query_id": q0, "answer": -1},  # double click / other tab
        {"query_id": 99, "answer": 1},
    ):  # a query never asked
        r = client.post("/api/answer", json=body, headers=H)
        assert r.status_code == 409, r.text
        assert "nothing was changed" in r.json()["detail"]
    assert (run_dir / "answers.jsonl").read_bytes() == before
    assert session.n_answered == 1
    assert [(r["query_id"], r["answer"]) for r in records(run_dir)] == [(q0, 1)]


def test_undo(study):
    client, session, run_dir = study
    st = client.get("/api/state").json()
    q0 = st["query"]["id"]
    r = client.post("/api/undo", json={"query_id": q0}, headers=H)
    assert r.status_code == 409 and "no answer" in r.json()["detail"]
    for body in ({}, {"query_id": "x"}, {"query_id": 0, "more": 1}):
        assert client.post("/api/undo", json=body, headers=H).status_code == 422
    q1 = client.post("/api/answer", json={"query_id": q0, "answer": -1}, headers=H).json()["query"]["id"]
    # an undo naming the query the page showed before (a replayed request) is refused
    assert client.post("/api/undo", json={"query_id": q0}, headers=H).status_code == 409
    r = client.post("/api/undo", json={"query_id": q1}, headers=H)
    assert r.status_code == 200
    st = r.json()
    assert st["n_answered"] == 0 and st["query"]["id"] == q0
    assert client.post("/api/undo", json={"query_id": q1}, headers=H).status_code == 409  # replayed
    assert [(r["type"], r["query_id"]) for r in records(run_dir)] == [("answer", q0), ("undo", q0)]
    assert session.n_answered == 0


def test_a_whole_study_and_the_weights(study):
    client, session, run_dir = study
    assert client.get("/api/weights.json").status_code == 409
    st = client.get("/api/state").json()
    answers = [1, -1, -1, 1]
    asked = []
    for a in answers:
        asked.append(st["query"]["id"])
        r = client.post("/api/answer", json={"query_id": st["query"]["id"], "answer": a}, headers=H)
        assert r.status_code == 200
        st = r.json()
    assert st["done"] is True and st["query"] is None and st["n_answered"] == 4
    assert [(r["query_id"], r["answer"]) for r in records(run_dir)] == list(zip(asked, answers, strict=True))
    on_disk = json.loads((run_dir / "weights.json").read_text())
    assert on_disk["n_answers"] == 4 and on_disk["complete"] is True
    assert st["weights"]["w_scaled"] == pytest.approx(on_disk["w_scaled"])
    r = client.get("/api/weights.json")
    assert r.status_code == 200 and "attachment" in r.headers["content-disposition"]
    assert r.json()["w_raw"] == pytest.approx(on_disk["w_raw"])
    assert client.app.state.study.finished.is_set()
    r = client.post("/api/answer", json={"query_id": asked[-1], "answer": 1}, headers=H)
    assert r.status_code == 409 and "complete" in r.json()["detail"]
    # undo after the end reopens the last query
    r = client.post("/api/undo", json={"query_id": None}, headers=H)
    assert r.status_code == 200 and r.json()["query"]["id"] == asked[-1]
    assert not client.app.state.study.finished.is_set()
    on_disk = json.loads((run_dir / "weights.json").read_text())  # it describes the answers on disk again
    assert on_disk["n_answers"] == 3 and on_disk["complete"] is False and on_disk["stopped_because"] is None


def test_weak_study_accepts_about_the_same(tmp_path):
    run_dir = tmp_path / "weak"
    app = create_app(make_session(run_dir, weak=True, n_queries=2), TOKEN)
    with TestClient(app, cookies=READS) as client:
        st = client.get("/api/state").json()
        assert st["weak"] is True
        r = client.post("/api/answer", json={"query_id": st["query"]["id"], "answer": 0}, headers=H)
        assert r.status_code == 200 and r.json()["n_answered"] == 1
    assert records(run_dir)[0]["answer"] == 0


def test_resume_after_restart_keeps_answers_and_the_pending_query(tmp_path):
    run_dir = tmp_path / "run"
    app = create_app(make_session(run_dir), TOKEN)
    with TestClient(app, cookies=READS) as client:
        st = client.get("/api/state").json()
        for a in (1, -1):
            st = client.post(
                "/api/answer", json={"query_id": st["query"]["id"], "answer": a}, headers=H
            ).json()
        pending = st["query"]
    app.state.study.media.stop()
    app2 = create_app(PreferenceSession.open(run_dir), "other-token")
    with TestClient(app2, cookies=dict([reads_cookie("other-token")])) as client:
        st = client.get("/api/state").json()
        assert st["n_answered"] == 2
        assert {k: st["query"][k] for k in ("id", "a", "b")} == {k: pending[k] for k in ("id", "a", "b")}
        # the old page's token no longer works
        assert (
            client.post("/api/answer", json={"query_id": pending["id"], "answer": 1}, headers=H).status_code
            == 403
        )
        r = client.post(
            "/api/answer",
            json={"query_id": pending["id"], "answer": 1},
            headers={"X-Prefnav-Token": "other-token"},
        )
        assert r.status_code == 200 and r.json()["n_answered"] == 3


def test_media_routes_refuse_what_is_not_there(study):
    client, _, _ = study
    for url in (
        "/media/0/topdown.png",
        "/media/999/topdown.png",
        "/media/0/config.json",
        "/media/0/..%2Fconfig.json",
        "/media/-1/camera.jpg",
    ):
        assert client.get(url).status_code == 404, url


def test_timing_is_logged(study):
    client, _, run_dir = study
    assert (
        client.post(
            "/api/timing", json={"query_id": 0, "roundtrip_ms": 12.5, "decision_ms": 800}, headers=H
        ).status_code
        == 200
    )
    assert client.post("/api/timing", json={"query_id": 0, "roundtrip_ms": -1}, headers=H).status_code == 422
    rec = json.loads((run_dir / "ui_timings.jsonl").read_text())
    assert rec["roundtrip_ms"] == 12.5


def test_host_names():
    from prefnav.ui.app import host_name

    assert host_name("127.0.0.1:8000") == "127.0.0.1"
    assert host_name("LocalHost") == "localhost"
    assert host_name("[::1]:80") == "::1"
    assert host_name("::1") == "::1"
    assert host_name("") == ""


def test_other_host_headers_are_refused_reads_included(tmp_path):
    """DNS rebinding: a page that re-resolves its own name to 127.0.0.1 sends that name as Host."""
    run_dir = tmp_path / "run"
    app = create_app(make_session(run_dir), TOKEN, allowed_hosts=frozenset({"127.0.0.1", "localhost"}))
    with TestClient(app, base_url="http://127.0.0.1:8123", cookies=READS) as client:
        assert client.get("/api/state").status_code == 200
        assert client.get("/api/state", headers={"host": "localhost:8123"}).status_code == 200
        qid = client.get("/api/state").json()["query"]["id"]
        for path in ("/", "/api/state", "/api/weights.json", "/api/media/0"):
            r = client.get(path, headers={"host": "rebind.example:8123"})
            assert r.status_code == 403 and "Host" in r.json()["detail"], path
        r = client.post("/api/answer", json={"query_id": qid, "answer": 1}, headers={**H, "host": "rebind.example"})
        assert r.status_code == 403
    assert records(run_dir) == []
    app.state.study.media.stop()


def test_served_on_loopback_checks_the_host_header(tmp_path):
    import http.client

    from prefnav.ui.app import start_server

    run_dir = tmp_path / "run"
    server = start_server(make_session(run_dir), "127.0.0.1", 0, run_dir=run_dir)
    try:
        for host, status in ((f"127.0.0.1:{server.port}", 200), (f"localhost:{server.port}", 200),
                             ("rebind.example", 403)):
            conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=10)
            conn.request("GET", "/api/state", headers={"Host": host, "X-Prefnav-Token": server.token})
            assert conn.getresponse().status == status, host
            conn.close()
    finally:
        server.stop()
        server.app.state.study.media.stop()


def test_measured_seconds_are_recorded_beside_the_answer(study):
    client, session, run_dir = study
    qid = client.get("/api/state").json()["query"]["id"]
    r = client.post("/api/answer", json={"query_id": qid, "answer": 1, "seconds": 7.25}, headers=H)
    assert r.status_code == 200, r.text
    qid = r.json()["query"]["id"]
    r = client.post("/api/answer", json={"query_id": qid, "answer": -1, "seconds": 12}, headers=H)  # an int is fine
    assert r.status_code == 200, r.text
    qid = r.json()["query"]["id"]
    assert client.post("/api/answer", json={"query_id": qid, "answer": 1}, headers=H).status_code == 200
    assert [rec.get("seconds") for rec in records(run_dir)] == [7.25, 12, None]
    assert session.human_seconds()["n_measured"] == 2 and session.human_seconds()["measured_s"] == 19.25


@pytest.mark.parametrize(
    "seconds, why",
    [
        (-0.5, "greater than or equal to 0"),
        (86400, "less than 86400"),
        (1e12, "less than 86400"),
        ("3", "valid number"),
        (True, "valid number"),
    ],
)
def test_bad_seconds_are_refused_and_nothing_is_written(study, seconds, why):
    client, session, run_dir = study
    qid = client.get("/api/state").json()["query"]["id"]
    r = client.post("/api/answer", json={"query_id": qid, "answer": 1, "seconds": seconds}, headers=H)
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert "malformed" in detail and "seconds" in detail and why in detail
    assert records(run_dir) == [] and session.n_answered == 0


def test_non_finite_seconds_are_refused(study):
    client, _, run_dir = study
    qid = client.get("/api/state").json()["query"]["id"]
    for raw in ("NaN", "Infinity", "-Infinity"):
        body = f'{{"query_id": {qid}, "answer": 1, "seconds": {raw}}}'.encode()
        r = client.post("/api/answer", content=body, headers={**H, "Content-Type": "application/json"})
        assert r.status_code == 422 and "seconds" in r.json()["detail"], raw
    assert records(run_dir) == []


def test_state_says_when_the_study_stops_and_what_the_query_costs(study):
    client, session, _ = study
    st = client.get("/api/state").json()
    assert st["stop_at"] is None and st["stopped_because"] is None
    assert st["expected_cosine"] == pytest.approx(session.expected_cosine, abs=1e-4)
    assert st["fast_forward"] == session.time_model.fast_forward
    q = session.ask()
    assert st["query"]["modelled_seconds"] == pytest.approx(session.modelled_seconds(q), abs=0.01)
    while not st["done"]:
        st = client.post("/api/answer", json={"query_id": st["query"]["id"], "answer": 1}, headers=H).json()
    assert st["n_answered"] == 4 and st["stopped_because"] == "fixed_count" and st["query"] is None
    assert st["weights"]["stopped_because"] == "fixed_count"


@pytest.mark.parametrize("stop_at, n_queries, why, n_answers", [(0.01, 10, "target", 1), (0.99, 2, "budget", 2)])
def test_stop_at_target_or_budget(tmp_path, stop_at, n_queries, why, n_answers):
    run_dir = tmp_path / "run"
    app = create_app(make_session(run_dir, n_queries=n_queries, stop_at=stop_at), TOKEN)
    with TestClient(app, cookies=READS) as client:
        st = client.get("/api/state").json()
        assert st["stop_at"] == stop_at and st["stopped_because"] is None and st["n_queries"] == n_queries
        while not st["done"]:
            r = client.post("/api/answer", json={"query_id": st["query"]["id"], "answer": 1}, headers=H)
            assert r.status_code == 200, r.text
            st = r.json()
        assert st["stopped_because"] == why and st["n_answered"] == n_answers
        assert (st["expected_cosine"] >= stop_at) == (why == "target")
    app.state.study.media.stop()


def test_media_manifest_has_crawl_intervals(tmp_path):
    from ui_sets import speed_set

    run_dir = tmp_path / "run"
    ts = speed_set([np.zeros(30), np.r_[np.full(10, 8.0), np.zeros(20)], np.full(20, 8.0)])
    app = create_app(make_session(run_dir, ts), TOKEN)
    with TestClient(app, cookies=READS) as client:
        got = [client.get(f"/api/media/{i}").json() for i in range(3)]
    app.state.study.media.stop()
    assert [m["crawl_s"] for m in got] == [[[0.0, 3.0]], [[1.0, 3.0]], []]
    assert [m["duration_s"] for m in got] == [3.0, 3.0, 2.0]


def test_skip_records_the_pair_and_asks_another(study):
    client, session, run_dir = study
    st = client.get("/api/state").json()
    q = st["query"]
    r = client.post("/api/skip", json={"query_id": q["id"], "seconds": 2.5}, headers=H)
    assert r.status_code == 200, r.text
    st = r.json()
    assert st["n_skipped"] == 1 and st["n_answered"] == 0
    assert {st["query"]["a"], st["query"]["b"]} != {q["a"], q["b"]}
    rec = records(run_dir)[-1]
    assert rec["type"] == "skip" and rec["query_id"] == q["id"] and rec["seconds"] == 2.5
    # a replayed skip (another tab) is refused with a message for people and changes nothing
    r = client.post("/api/skip", json={"query_id": q["id"]}, headers=H)
    assert r.status_code == 409 and "out of date" in r.json()["detail"] and len(records(run_dir)) == 1
    assert client.post("/api/skip", json={"query_id": st["query"]["id"]}).status_code == 403  # token
    r = client.post("/api/undo", json={"query_id": st["query"]["id"]}, headers=H)  # undo takes back the skip
    assert r.status_code == 200 and r.json()["query"]["id"] == q["id"] and r.json()["n_skipped"] == 0


def test_trust_panel_state(study):
    client, session, _ = study
    st = client.get("/api/state").json()
    t = st["trust"]
    assert t["stop_at"] is None and t["more_answers"] is None and 0 <= t["expected_cosine"] <= 1
    assert [w["name"] for w in t["weights"]] == list(session.trajset.feature_names)
    for w in t["weights"]:
        assert w["reference"] == (w["sign_probability"] is None)
        assert w["determined"] == (w["sign_probability"] is not None and w["sign_probability"] >= 0.95)


def test_more_answers_extrapolates_one_minus_cosine_like_one_over_n():
    from prefnav.stopping import more_answers

    assert more_answers(3, 0.5, 0.95, 100) is None  # too few answers to say
    assert more_answers(10, 0.9, None, 100) is None  # no stopping rule
    assert more_answers(10, 0.96, 0.95, 100) == 0
    assert more_answers(10, 0.9, 0.95, 100) == 10  # 1 − e halves when n doubles
    assert more_answers(10, 0.5, 0.95, 40) == 30  # at most the budget left


def test_go_on_past_the_target_then_finish_closes(tmp_path):
    from prefnav.learning.users import SoftmaxUser

    run_dir = tmp_path / "run"
    session = make_session(run_dir, n_queries=30, stop_at=0.6)
    app = create_app(session, TOKEN, run_dir)
    user = SoftmaxUser(np.ones(6) / np.sqrt(6), beta=20.0)
    phi = session.scaling.apply(session.trajset.phi)
    with TestClient(app, cookies=READS) as client:
        st = client.get("/api/state").json()
        assert client.post("/api/continue", json={"query_id": st["query"]["id"]}, headers=H).status_code == 409
        while not st["done"]:
            q = st["query"]
            a = user.answer(phi[q["a"]] - phi[q["b"]], np.random.default_rng(q["id"]))
            st = client.post("/api/answer", json={"query_id": q["id"], "answer": int(a)}, headers=H).json()
        assert st["stopped_because"] == "target" and st["can_continue"] and not st["can_finish"]
        assert st["trust"]["target_met"] and st["trust"]["more_answers"] in (None, 0)
        n = st["n_answered"]
        st = client.post("/api/continue", json={"query_id": None}, headers=H).json()
        assert not st["done"] and st["continued"] and st["can_finish"] and st["query"] is not None
        assert json.loads((run_dir / "weights.json").read_text())["complete"] is False
        r = client.post("/api/finish", json={"query_id": st["query"]["id"]}, headers=H)
        assert r.status_code == 200 and r.json()["closed"] and r.json()["stopped_because"] == "person"
        assert app.state.study.closed.is_set()
        w = json.loads((run_dir / "weights.json").read_text())
        assert w["complete"] is True and w["stopped_because"] == "person" and w["n_answers"] == n
        r = client.post("/api/undo", json={"query_id": None}, headers=H)  # closed: nothing changes any more
        assert r.status_code == 409 and "finished" in r.json()["detail"]
    app.state.study.media.stop()


def test_finish_before_the_target_is_refused_and_page_prefs_persist(study):
    client, _, run_dir = study
    (run_dir / "page.json").unlink()  # a study that has not shown its instructions card yet
    st = client.get("/api/state").json()
    r = client.post("/api/finish", json={"query_id": st["query"]["id"]}, headers=H)
    assert r.status_code == 409 and "close the tab" in r.json()["detail"]
    assert st["instructions_seen"] is False
    assert client.post("/api/page", json={"instructions_seen": True}).status_code == 403
    r = client.post("/api/page", json={"instructions_seen": "yes"}, headers=H)
    assert r.status_code == 422
    assert client.post("/api/page", json={"instructions_seen": True}, headers=H).json()["instructions_seen"]
    assert client.get("/api/state").json()["instructions_seen"] is True


def test_state_carries_the_person_model_and_attention_checks(tmp_path):
    fixed = create_app(make_session(tmp_path / "fixed"), TOKEN)
    with TestClient(fixed, cookies=READS) as client:
        est = client.get("/api/state").json()["estimate"]
        assert est["person"] is None and est["attention_checks"] is None
    fixed.state.study.media.stop()

    # before any answer the prior's β and ε: the update's compilation (~10 s) is the browser test's
    app = create_app(make_session(tmp_path / "inferred", person_model="inferred", check_every=2), TOKEN)
    with TestClient(app, cookies=READS) as client:
        st = client.get("/api/state").json()
    app.state.study.media.stop()
    person = st["estimate"]["person"]
    lo, hi = person["beta_90"]
    assert np.isfinite(person["beta"]) and 0 < lo <= person["beta"] <= hi and np.isfinite(hi)
    assert 0 <= person["lapse_90"][0] <= person["lapse"] <= person["lapse_90"][1] <= 1
    assert person["line"].startswith(("Answers were", "How consistent the answers are")) and "β ≈" in person["line"]
    # the synthetic set has no route groups, so no check pairs: the checks are on, none asked
    assert st["estimate"]["attention_checks"] == {"asked": 0, "answered": 0, "passed": 0, "failed": 0}
