"""Who a request is in a study of several people: each participant's token (header, link, reads cookie), the
researcher's (the study's own), a revoked link, and a participants file that is no secret any more."""

from __future__ import annotations

import os

import pytest
from fastapi.testclient import TestClient
from ui_sets import TOKEN, make_session

from prefnav import participants
from prefnav.ui.app import create_app, reads_cookie


@pytest.fixture
def study(tmp_path):
    run = tmp_path / "run"
    session = make_session(run, n_queries=6, person_model="inferred")
    ana, ben = participants.invite(run, ["ana", "ben"])
    app = create_app(session, TOKEN, run)
    with TestClient(app) as client:
        yield client, run, ana, ben
    app.state.study.media.stop()
    session.close()


def _h(p):
    return {"X-Prefnav-Token": p if isinstance(p, str) else p.token}


def test_each_token_is_its_participant(study):
    client, _, ana, ben = study
    a, b = client.get("/api/state", headers=_h(ana)).json(), client.get("/api/state", headers=_h(ben)).json()
    assert a["participant"] == "ana" and b["participant"] == "ben" and a["query"]["id"] != b["query"]["id"]


def test_the_link_sets_a_reads_cookie_that_is_the_participants_own(study):
    client, _, ana, ben = study
    r = client.get(f"/?token={ana.token}")
    assert r.status_code == 200
    name, value = reads_cookie(TOKEN, "ana")
    assert client.cookies.get(name) == value and value != reads_cookie(TOKEN)[1] != reads_cookie(TOKEN, "ben")[1]
    assert client.get("/api/state").json()["participant"] == "ana"  # the cookie alone: ana's reads
    assert client.post("/api/answer", json={"query_id": 0, "answer": 1}).status_code == 403  # writes need the token


def test_the_researchers_link_opens_their_page_and_answers_nothing(study):
    client, _, ana, _ = study
    r = client.get(f"/?token={TOKEN}", follow_redirects=False)
    assert r.status_code == 303 and r.headers["location"] == f"researcher?token={TOKEN}"
    assert "researcher.js" in client.get(f"/researcher?token={TOKEN}").text
    st = client.get("/api/researcher", headers=_h(TOKEN)).json()
    assert [p["name"] for p in st["participants"]] == ["ana", "ben"]
    r = client.post("/api/answer", json={"query_id": 0, "answer": 1}, headers=_h(TOKEN))
    assert r.status_code == 403 and "researcher" in r.json()["detail"]
    assert client.get("/api/state", headers=_h(TOKEN)).status_code == 403
    for path in ("/api/researcher", "/researcher"):
        r = client.get(path, headers=_h(ana))
        assert r.status_code == 403 and "researcher" in r.json()["detail"]


def test_a_revoked_link_stops_at_once_and_an_invited_one_starts(study):
    client, run, ana, _ = study
    assert client.get("/api/state", headers=_h(ana)).status_code == 200
    participants.revoke(run, "ana")
    assert client.get("/api/state", headers=_h(ana)).status_code == 403
    cy, = participants.invite(run, ["cy"])
    assert client.get("/api/state", headers=_h(cy)).json()["participant"] == "cy"


def test_a_participants_file_others_may_read_lets_no_participant_in(study):
    client, run, ana, _ = study
    os.chmod(run / participants.PARTICIPANTS, 0o644)
    assert client.get("/api/state", headers=_h(ana)).status_code == 403
    assert client.get("/api/researcher", headers=_h(TOKEN)).status_code == 200  # the researcher still sees the study


def test_the_researchers_status_is_recomputed_at_most_every_few_seconds(study, monkeypatch):
    from prefnav.ui import app as app_mod

    client, _, ana, _ = study
    assert client.get("/api/researcher", headers=_h(TOKEN)).json()["n_answered"] == 0
    qid = client.get("/api/state", headers=_h(ana)).json()["query"]["id"]
    assert client.post("/api/answer", json={"query_id": qid, "answer": 1}, headers=_h(ana)).status_code == 200
    st = client.get("/api/researcher", headers=_h(TOKEN)).json()
    assert st["n_answered"] == 0 and st["up_to_date"] is False  # within STATUS_EVERY_S: the one before
    monkeypatch.setattr(app_mod, "STATUS_EVERY_S", 0.0)
    st = client.get("/api/researcher", headers=_h(TOKEN)).json()
    assert st["n_answered"] == 1 and st["up_to_date"] is True
