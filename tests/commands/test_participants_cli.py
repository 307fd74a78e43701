"""`prefnav serve --participants`, `prefnav invite` (and --revoke) on a running server, `prefnav status` and the
export of a study of several people, through the real commands."""

from __future__ import annotations

import json
import re
import signal

import httpx
import pytest
from test_serve import Server, make_run

from prefnav import cli


def _links(lines: list[str]) -> dict[str, str]:
    """name → link of the lines `  NAME: http://...` a command printed."""
    return {m.group(1): m.group(2) for line in lines if (m := re.match(r"\s+([\w.-]+): (http://\S+)", line))}


def _get(link: str, path: str = "/api/state") -> httpx.Response:
    base, token = link.split("?token=")
    return httpx.get(base.rstrip("/") + path, headers={"X-Prefnav-Token": token}, timeout=60)


def test_serve_invites_and_prints_each_link_and_invite_works_while_it_runs(tmp_path, capsys):
    run = make_run(tmp_path / "run", n_queries=6)
    server = Server(run, "--participants", "ana,ben")
    try:
        assert "researcher" in server.url  # the first address printed: the researcher's page
        deadline_lines = server.out
        for _ in range(600):
            if len(_links(deadline_lines)) >= 2:
                break
            __import__("time").sleep(0.05)
        links = _links(server.out)
        assert set(links) == {"ana", "ben"}
        st = _get(links["ana"]).json()
        assert st["participant"] == "ana"
        r = httpx.post(links["ana"].split("?")[0] + "api/answer", json={"query_id": st["query"]["id"], "answer": 1},
                       headers={"X-Prefnav-Token": links["ana"].split("token=")[1]}, timeout=60)
        assert r.status_code == 200 and r.json()["n_answered_by_you"] == 1
        assert cli.main(["invite", str(run), "cy"]) == 0
        cy = _links(capsys.readouterr().out.splitlines())["cy"]
        assert cy.split("?")[0] == links["ana"].split("?")[0]  # at the address the study is served on
        assert _get(cy).json()["participant"] == "cy"
        assert cli.main(["invite", str(run), "--revoke", "ben"]) == 0
        assert _get(links["ben"]).status_code == 403
        status = _get(server.url.replace("/researcher?", "/?"), "/api/researcher").json()
        assert [p["name"] for p in status["participants"]] == ["ana", "ben", "cy"]
    finally:
        server.proc.send_signal(signal.SIGINT)
        server.proc.wait(60)
    assert cli.main(["status", str(run)]) == 0
    out = capsys.readouterr().out
    assert "1 of 6 answers" in out and "ana" in out and "(revoked)" in out
    assert cli.main(["status", str(run), "--json", "--exclude", "ana", "--weights", str(tmp_path / "w.json")]) == 0
    st = json.loads(capsys.readouterr().out)
    assert st["excluded"] == ["ana"] and st["n_pooled"] == 0
    w = json.loads((tmp_path / "w.json").read_text())
    assert w["n_answers"] == 0 and [p["excluded"] for p in w["participants"]] == [True, False, False]
    assert cli.main(["export", str(run), "--out", "-"]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[1].startswith("ana,")


@pytest.mark.parametrize("argv, message", [([], "name participants"), (["a b"], "participant's name"),
                                           (["--revoke", "zed"], "never invited"), (["researcher"], "reserved")])
def test_invite_user_errors(tmp_path, capsys, argv, message):
    run = make_run(tmp_path / "run")
    assert cli.main(["invite", str(run), *argv]) == 2
    assert message in capsys.readouterr().err


def test_status_refuses_an_unknown_exclusion_and_a_non_study(tmp_path, capsys):
    run = make_run(tmp_path / "run")
    assert cli.main(["status", str(run), "--exclude", "zed"]) == 2
    assert "not participants" in capsys.readouterr().err
    assert cli.main(["status", str(tmp_path)]) == 2
    assert "holds no study" in capsys.readouterr().err
