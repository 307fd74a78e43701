"""Several people through the real HTTP server at once: five participants answer concurrently while their pages poll
(httpx, more than ten requests in flight); no answer is lost, duplicated or given to the wrong person, and the
folder checks clean."""

from __future__ import annotations

import asyncio
import json

import httpx
import numpy as np
import pytest
from ui_sets import TOKEN, make_session

from prefnav import folder_check, participants
from prefnav.ui.app import start_server

FIVE = (0.3, 1.0, 1.0, 4.0, 4.0)  # the participants' β; the last answers at random after `random_after` answers


def test_three_participants_answer_at_once_and_every_answer_lands_with_its_person(tmp_path):
    _study(tmp_path, (1.0, 4.0, 4.0), each=3, random_after=1, pollers=4)


@pytest.mark.slow
def test_five_participants_answer_at_once_and_every_answer_lands_with_its_person(tmp_path):
    _study(tmp_path, FIVE, each=10, random_after=5, pollers=2)


def _study(tmp_path, betas, each, random_after, pollers):
    """betas: each participant's; the last answers at random after random_after answers; each: answers per
    participant; pollers: requests each participant's page keeps polling with while the person answers."""
    run = tmp_path / "run"
    session = make_session(run, n_queries=len(betas) * each, person_model="inferred", belief="reference",
                           ref_proposals=20_000)
    people = participants.invite(run, [f"p{i + 1}" for i in range(len(betas))])
    phi = session.scaling.apply(session.trajset.phi)
    w = np.arange(1.0, 7.0) / np.linalg.norm(np.arange(1.0, 7.0))
    server = start_server(session, token=TOKEN, run_dir=run)
    base = f"http://127.0.0.1:{server.port}"
    given: list[tuple[str, int, int]] = []  # (participant, query id, answer) of every answer the server took
    flight = {"now": 0, "max": 0}

    async def request(client, method, path, token, **kw):
        flight["now"] += 1
        flight["max"] = max(flight["max"], flight["now"])
        try:
            return await client.request(method, base + path, headers={"X-Prefnav-Token": token}, **kw)
        finally:
            flight["now"] -= 1

    async def person(client, k, p):
        rng = np.random.default_rng(k)
        for n in range(each):
            st = (await request(client, "GET", "/api/state", p.token)).json()
            assert st["participant"] == p.name
            q = st["query"]
            u = float(w @ (phi[q["a"]] - phi[q["b"]]))
            random = k == len(betas) - 1 and n >= random_after
            p_a = 1 / (1 + np.exp(-betas[k] * u))
            answer = int(rng.choice([1, -1])) if random else (1 if rng.random() < p_a else -1)
            r = await request(client, "POST", "/api/answer", p.token, json={"query_id": q["id"], "answer": answer})
            assert r.status_code == 200, r.text
            given.append((p.name, q["id"], answer))
            assert r.json()["n_answered_by_you"] == n + 1

    async def poll(client, p, stop):
        while not stop.is_set():
            r = await request(client, "GET", "/api/state", p.token)
            assert r.status_code == 200 and r.json()["participant"] == p.name
            await asyncio.sleep(0.05)

    async def main():
        stop = asyncio.Event()
        limits = httpx.Limits(max_connections=64)
        async with httpx.AsyncClient(timeout=120, limits=limits) as client:
            polling = [asyncio.create_task(poll(client, p, stop)) for p in people for _ in range(pollers)]
            await asyncio.gather(*(person(client, k, p) for k, p in enumerate(people)))
            stop.set()
            await asyncio.gather(*polling)
            return (await request(client, "GET", "/api/researcher", TOKEN)).json()

    try:
        status = asyncio.run(main())
    finally:
        server.stop()
        session.close()
    assert flight["max"] >= 10
    recs = [json.loads(line) for line in (run / "answers.jsonl").read_text().splitlines()]
    asked = {json.loads(line)["id"]: json.loads(line)["participant"]
             for line in (run / "queries.jsonl").read_text().splitlines()}
    assert sorted((r["participant"], r["query_id"], r["answer"]) for r in recs) == sorted(given)  # none lost or extra
    assert len({r["query_id"] for r in recs}) == len(recs) == len(betas) * each  # none twice
    assert all(asked[r["query_id"]] == r["participant"] for r in recs)  # each to the person it was asked to
    assert [r["seq"] for r in recs] == list(range(len(recs)))
    assert {p["name"]: p["n_answered"] for p in status["participants"]} == {p.name: each for p in people}
    assert status["done"] and status["n_answered"] == len(betas) * each
    found, _, _ = folder_check.problems(run)
    assert found == []
