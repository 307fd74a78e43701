"""participants.json: invite, revoke, new tokens, and the file refused when it is no secret or not prefnav's."""

from __future__ import annotations

import json
import os
import threading

import pytest

from prefnav import participants
from prefnav.store import RunFolderError


@pytest.fixture
def run(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    return tmp_path


def test_invite_gives_each_person_a_token_of_their_own_in_a_private_file(run):
    ana, ben = participants.invite(run, ["ana", "ben"])
    assert ana.name == "ana" and ben.name == "ben" and ana.token != ben.token and len(ana.token) >= 16
    assert (run / participants.PARTICIPANTS).stat().st_mode & 0o777 == 0o600
    reg = participants.read(run)
    assert reg.names == ("ana", "ben") and reg.by_token(ben.token).name == "ben" and reg.by_token("nope" * 5) is None
    again, = participants.invite(run, ["ana"])  # invited again: the same link
    assert again.token == ana.token
    fresh, = participants.invite(run, ["ana"], new_token=True)
    assert fresh.token != ana.token and participants.read(run).by_token(ana.token) is None


def test_revoke_stops_the_link_and_keeps_the_name(run):
    ana, _ = participants.invite(run, ["ana", "ben"])
    r = participants.revoke(run, "ana")
    assert not r.active and participants.read(run).by_token(ana.token) is None
    assert participants.read(run).names == ("ana", "ben")
    assert participants.revoke(run, "ana").revoked == r.revoked  # twice: the first time stays
    with pytest.raises(KeyError, match="never invited"):
        participants.revoke(run, "cy")
    back, = participants.invite(run, ["ana"])  # invited again after a revoke: a new link
    assert back.active and back.token != ana.token


@pytest.mark.parametrize("name", ["", "a b", "-x", "x" * 33, "researcher", "person", "ä", "a/b", 3])
def test_bad_names_are_refused(run, name):
    with pytest.raises(ValueError):
        participants.invite(run, [name])
    assert not (run / participants.PARTICIPANTS).exists()


def test_a_name_given_twice_is_refused(run):
    with pytest.raises(ValueError, match="twice"):
        participants.invite(run, ["ana", "ana"])


def test_a_file_others_may_read_is_refused_until_new_tokens(run):
    old, = participants.invite(run, ["ana"])
    os.chmod(run / participants.PARTICIPANTS, 0o644)
    with pytest.raises(RunFolderError, match="read by others.*--new-tokens"):
        participants.read(run)
    new, = participants.new_tokens(run)
    assert new.token != old.token and participants.read(run).by_token(new.token).name == "ana"


@pytest.mark.parametrize("content", ["not json", "[]", '{"version": 2, "participants": []}',
                                     '{"version": 1, "participants": [{"name": "ana"}]}',
                                     '{"version": 1, "participants": [{"name": "ana", "token": "short", '
                                     '"invited": 1, "revoked": null}]}'])
def test_a_file_prefnav_did_not_write_is_refused(run, content):
    p = run / participants.PARTICIPANTS
    p.write_text(content)
    os.chmod(p, 0o600)
    with pytest.raises(RunFolderError):
        participants.read(run)


def test_two_names_with_one_token_are_refused(run):
    a, b = participants.invite(run, ["ana", "ben"])
    p = run / participants.PARTICIPANTS
    obj = json.loads(p.read_text())
    obj["participants"][1]["token"] = a.token
    p.write_text(json.dumps(obj))
    with pytest.raises(RunFolderError, match="same token"):
        participants.read(run)


def test_invitations_at_once_are_all_kept(run):
    names = [f"p{i}" for i in range(12)]
    threads = [threading.Thread(target=participants.invite, args=(run, [n])) for n in names]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sorted(participants.read(run).names) == sorted(names)


def test_no_study_no_invitation(tmp_path):
    with pytest.raises(RunFolderError, match="no study"):
        participants.invite(tmp_path, ["ana"])


def test_link_and_names_of():
    p = participants.Participant("ana", "t" * 20, 0.0)
    assert participants.link("http://127.0.0.1:8000/?token=study", p) == f"http://127.0.0.1:8000/?token={'t' * 20}"
    assert participants.names_of("ana, ben,,cy") == ["ana", "ben", "cy"]
    with pytest.raises(ValueError):
        participants.names_of("ana,b c")
