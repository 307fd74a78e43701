"""The FastAPI app a person answers queries in (state, answer, undo, media, weights) and its server."""

from __future__ import annotations

import atexit
import hashlib
import hmac
import json
import logging
import math
import secrets
import socket
import threading
import time
import weakref
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs

from fastapi import Depends, FastAPI, Header, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, RedirectResponse, Response
from fastapi.staticfiles import StaticFiles
from pydantic import BaseModel, ConfigDict, Field, field_validator
from starlette.requests import cookie_parser

from prefnav import participants, set_meta, study_status
from prefnav.errors import disk_full
from prefnav.fsio import append_jsonl, atomic_write_json
from prefnav.querying.human_time import TimeModel
from prefnav.session import AnswerError
from prefnav.store import WEIGHTS, RunFolderError
from prefnav.ui import LOOPBACK_NAMES
from prefnav.ui.media import MediaCache
from prefnav.ui.summary import summarize
from prefnav.verdict import SIGN_CONFIDENCE, person_line

log = logging.getLogger(__name__)

STATIC = Path(__file__).parent / "static"
TOKEN_HEADER = "X-Prefnav-Token"
MANIFEST_PRIVATE = frozenset({"version", "fingerprint", "crawl_speed_kmh", "index"})  # cache bookkeeping only


def host_name(host_header: str) -> str:
    """The name part of a Host header: "127.0.0.1:8000" → "127.0.0.1", "[::1]:80" → "::1"."""
    h = host_header.strip().lower()
    if h.startswith("["):
        return h[1:h.find("]")] if "]" in h else h
    return (h.rsplit(":", 1)[0] if h.count(":") == 1 else h).rstrip(".")


MAX_BODY = 64 * 1024  # bytes: the page's bodies are under 1 KiB; a larger one is refused before it is read
NO_TOKEN = "missing or wrong session token: open the address that `prefnav serve` printed"
WRONG_HOST = "unexpected Host header: open the address that `prefnav serve` printed"


def reads_cookie(token: str, participant: str = "") -> tuple[str, str]:
    """The cookie that lets the page's own reads through (its scripts, images, fetches): name and value, both derived
    from the study's token (and, for a participant's page, their name). A browser sends a host's cookies to every
    port of it, so the cookie is never a token itself and opens reads only; the name differs per study token, so two
    studies served on one host keep apart."""
    name = "prefnav-" + hashlib.sha256(b"prefnav reads cookie\0" + token.encode()).hexdigest()[:12]
    what = b"prefnav reads" + (b"\0" + participant.encode() if participant else b"")
    return name, hmac.new(token.encode(), what, hashlib.sha256).hexdigest()


WHO = "prefnav_who"  # the request's scope["state"] key: "" for the study's own token, else a participant's name


def _pending_drives(q: Any, session: Any, participant: str | None = None) -> list[int]:
    """The drives to render first: the pending query's (q), then the participant's other pending queries'."""
    if q is None:
        return []
    out = [int(q.a), int(q.b)]
    pending = getattr(session, "pending", None)
    for p in (pending(participant) if pending is not None else [])[1:]:
        out += [int(p.a), int(p.b)]
    return list(dict.fromkeys(out))


class Guard:
    """Pure ASGI middleware in front of every route: it decides on the headers, before any of the body is read.

    In order: a Host header not in `allowed_hosts` (None: any) is 403; a request without the token is 403 (writes
    need it in X-Prefnav-Token; reads, GET and HEAD, may carry it there, in the URL as `?token=` (the printed link:
    the response then sets the reads cookie) or in the reads cookie); a body over `max_body` bytes is 413, from its
    Content-Length or, without one, as soon as it grows past. Only then is the body (at most max_body bytes) read
    and handed on."""

    def __init__(self, app: Any, token: str, allowed_hosts: frozenset[str] | None = None,
                 max_body: int = MAX_BODY, participants: Callable[[], Any] | None = None):
        self.app = app
        self.token = token.encode()
        self.study_token = token
        self.allowed_hosts = allowed_hosts
        self.max_body = int(max_body)
        # participants(): the study's participants.Registry now (a study of several people), or None
        self.participants = participants
        name, value = reads_cookie(token)
        self.cookie_name, self.cookie_value = name, value.encode()

    async def __call__(self, scope: dict[str, Any], receive: Callable[..., Any], send: Callable[..., Any]) -> None:
        if scope["type"] == "lifespan":
            await self.app(scope, receive, send)
            return
        if scope["type"] != "http":  # no websocket routes
            await send({"type": "websocket.close", "code": 1008})
            return
        headers: dict[bytes, list[bytes]] = {}
        for k, v in scope.get("headers", ()):
            headers.setdefault(k.lower(), []).append(v)
        hosts = headers.get(b"host", [])
        host = hosts[0].decode("latin-1") if len(hosts) == 1 else ""
        if self.allowed_hosts is not None and host_name(host) not in self.allowed_hosts:
            await _refuse(send, 403, WRONG_HOST)
            return
        via_url = False
        who = self._who(headers.get(b"x-prefnav-token", []))
        if who is None:
            if scope.get("method") not in ("GET", "HEAD"):
                await _refuse(send, 403, NO_TOKEN)
                return
            query = parse_qs(scope.get("query_string", b"").decode("latin-1")).get("token", [])
            who = self._who([query[-1].encode()] if query else [])
            via_url = who is not None
            if who is None:
                who = self._cookie_who(headers.get(b"cookie", []))
            if who is None:
                await _refuse(send, 403, NO_TOKEN)
                return
        scope = {**scope, "state": {**scope.get("state", {}), WHO: who}}
        lengths = headers.get(b"content-length", [])
        try:
            announced = max((int(v) for v in lengths), default=0)
        except ValueError:
            await _refuse(send, 400, "malformed Content-Length: nothing changed")
            return
        if announced > self.max_body:
            await _refuse(send, 413, self._too_large())
            return
        body, more = bytearray(), True
        while more:
            message = await receive()
            if message["type"] != "http.request":  # the client went away
                return
            body += message.get("body", b"")
            if len(body) > self.max_body:
                await _refuse(send, 413, self._too_large())
                return
            more = bool(message.get("more_body", False))
        replayed = False

        async def replay() -> dict[str, Any]:
            nonlocal replayed
            if replayed:
                return await receive()  # after the body: a disconnect, when it comes
            replayed = True
            return {"type": "http.request", "body": bytes(body), "more_body": False}

        async def send_with_cookie(message: dict[str, Any]) -> None:
            if message["type"] == "http.response.start":
                name, value = reads_cookie(self.study_token, who)
                cookie = f"{name}={value}; Path=/; HttpOnly; SameSite=Strict".encode()
                message = {**message, "headers": [*message.get("headers", []), (b"set-cookie", cookie)]}
            await send(message)

        await self.app(scope, replay, send_with_cookie if via_url else send)

    def _registry(self) -> Any:
        return self.participants() if self.participants is not None else None

    def _who(self, given: list[bytes]) -> str | None:
        """Whose token this is: "" for the study's own, a participant's name for theirs (an active one), else None."""
        if len(given) != 1:
            return None
        if hmac.compare_digest(given[0], self.token):
            return ""
        registry = self._registry()
        found = registry.by_token(given[0].decode("latin-1")) if registry is not None else None
        return found.name if found is not None else None

    def _cookie_who(self, cookie_headers: list[bytes]) -> str | None:
        """Whose reads cookie this is ("" for the study's own), or None."""
        cookies = cookie_parser(b"; ".join(cookie_headers).decode("latin-1"))
        value = cookies.get(self.cookie_name)
        if value is None:
            return None
        got = value.encode("latin-1", "replace")
        if hmac.compare_digest(got, self.cookie_value):
            return ""
        registry = self._registry()
        for p in registry.active if registry is not None else ():
            if hmac.compare_digest(got, reads_cookie(self.study_token, p.name)[1].encode()):
                return p.name
        return None

    def _too_large(self) -> str:
        return f"request body over {self.max_body} bytes: refused unread; nothing changed"


async def _refuse(send: Callable[..., Any], status: int, detail: str) -> None:
    """A JSON {"detail": …} response, sent without reading the request's body (the server discards or drops it)."""
    body = json.dumps({"detail": detail}).encode()
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"cache-control", b"no-store")]})
    await send({"type": "http.response.body", "body": body})


# Belief warm-ups still compiling: joined at exit, because XLA aborts the process ("terminate called …") when the
# interpreter tears down while one of its daemon threads is inside a compilation.
_WARMING: weakref.WeakSet[threading.Thread] = weakref.WeakSet()


@atexit.register
def _join_warm_ups(timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    for t in list(_WARMING):
        t.join(max(0.0, deadline - time.monotonic()))


class AnswerBody(BaseModel):
    """POST /api/answer: which query this answers, the answer (+1 = A, −1 = B, 0 = about the same) and,
    optionally, the seconds the person took on it as the page measured them (drives shown to the answer)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    query_id: int = Field(ge=0)
    answer: int  # strict: a bool or "1" is refused
    seconds: float | None = Field(default=None, ge=0, lt=86400, allow_inf_nan=False)

    @field_validator("answer")
    @classmethod
    def _one_of(cls, v: int) -> int:
        if v not in (-1, 0, 1):
            raise ValueError("answer must be +1 (A), -1 (B) or 0 (about the same)")
        return v


class UndoBody(BaseModel):
    """POST /api/undo: the query the page shows (None when done), so that a replayed undo is refused."""

    model_config = ConfigDict(extra="forbid", strict=True)
    query_id: int | None = Field(ge=0)


class SkipBody(BaseModel):
    """POST /api/skip: "can't tell" for the pending query (shown, never asked again, no information)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    query_id: int = Field(ge=0)
    seconds: float | None = Field(default=None, ge=0, lt=86400, allow_inf_nan=False)


class StudyBody(BaseModel):
    """POST /api/continue and /api/finish: the query the page shows (None on the done page): a stale tab is refused."""

    model_config = ConfigDict(extra="forbid", strict=True)
    query_id: int | None = Field(ge=0)


class PageBody(BaseModel):
    """POST /api/page: what the page remembers for this study (the instructions card was dismissed)."""

    model_config = ConfigDict(extra="forbid", strict=True)
    instructions_seen: bool


class TimingBody(BaseModel):
    """POST /api/timing: what the page measured for one answer (milliseconds)."""

    model_config = ConfigDict(extra="forbid")
    query_id: int = Field(ge=0)
    roundtrip_ms: float = Field(ge=0, le=3.6e6)
    decision_ms: float | None = Field(default=None, ge=0, le=8.64e7)


STALE = "This tab is out of date — it now shows the current question (nothing was changed)."
RESEARCHER_ONLY = ("this is the researcher's link: participants answer at their own links (`prefnav invite`); the "
                   "researcher's page is at /researcher")
PARTICIPANTS_ONLY = "the researcher's page needs the study's own link (the one `prefnav serve` printed for you)"
CLOSED = "The study was finished and the server is stopping: nothing was changed. Run `prefnav serve` to reopen it."
PAGE = "page.json"  # what the page remembers for a study
STATUS_EVERY_S = 5.0  # the researcher's status is recomputed at most this often


class Study:
    """One session behind one lock (the session is not thread-safe), plus its media cache."""

    def __init__(self, session: Any, token: str, run_dir: Path | None = None):
        self.session = session
        self.token = token
        if run_dir is None:
            run_dir = getattr(session, "run_dir", None) or getattr(
                getattr(session, "folder", None), "path", None
            )
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.lock = threading.Lock()
        media_dir = Path(self.run_dir) / "media" if self.run_dir is not None else None
        self.time_model = getattr(session, "time_model", None) or TimeModel()
        self.media = MediaCache(session.trajset, media_dir, time_model=self.time_model)
        self._media_dir = media_dir
        self._summaries: dict[int, dict[str, Any]] = {}
        self.notice: dict[str, Any] | None = None  # what a closed loop is doing, for the page (None: no loop)
        self.finished = threading.Event()  # the study is complete (weights.json written)
        self.closed = threading.Event()  # the person pressed Finish: the server may stop (a study of one person)
        self._registry: tuple[Any, participants.Registry] | None = None  # (file's stat key, its registry)
        # the researcher's status: what it was made of, the status, when (time.monotonic)
        self._status: tuple[Any, dict[str, Any], float] | None = None
        with self.lock:
            q = None if self.several else session.ask()  # a participant's first query is chosen when they come
            if session.done:
                self.finish_study()
        self.media.warm(_pending_drives(q, session))
        if not session.done:
            t = threading.Thread(target=self._warm_belief, name="prefnav-warm-belief", daemon=True)
            _WARMING.add(t)
            t.start()

    def registry(self) -> participants.Registry:
        """The study's participants as participants.json says now (read again when the file changed: `prefnav
        invite` and `--revoke` work on a running server). A file that cannot be trusted any more lets no one in."""
        if self.run_dir is None:
            return participants.Registry()
        try:
            st = (self.run_dir / participants.PARTICIPANTS).stat()
            key = (st.st_ino, st.st_mtime_ns, st.st_size, st.st_mode)
        except FileNotFoundError:
            key = None
        cached = self._registry
        if cached is None or cached[0] != key:
            try:
                reg = participants.read(self.run_dir)
            except RunFolderError as exc:
                log.error("%s; no participant can answer until it is fixed", exc)
                reg = participants.Registry(tuple(p._replace(revoked=p.revoked or 0.0)
                                                  for p in (cached[1].participants if cached else ())))
            cached = self._registry = (key, reg)
        return cached[1]

    @property
    def several(self) -> bool:
        """Whether this is a study of several people (anyone was ever invited)."""
        return bool(self.registry().participants)

    def participant_of(self, who: str) -> str | None:
        """The participant a request's identity (Guard: "" for the study's own token) answers as: None for the one
        person of a study without participants; 403 for the researcher's link in a study of several people."""
        if not self.several:
            if who:  # a participant's token in a study whose file was emptied
                raise HTTPException(403, NO_TOKEN)
            return None
        if not who:
            raise HTTPException(403, RESEARCHER_ONLY)
        return who

    def status(self) -> dict[str, Any]:
        """The researcher's view (study_status.status): every participant's progress, pace, consistency and
        agreement, and the pooled verdict; recomputed when an answer or the registry changed, at most every
        STATUS_EVERY_S seconds (it takes a second or more under the session's lock, which answers wait for)."""
        reg = self.registry()
        with self.lock:
            key = (self.session.answers_seq, reg)
            cached = self._status
            fresh = cached is not None and time.monotonic() - cached[2] < STATUS_EVERY_S
            if cached is None or (cached[0] != key and not fresh):
                cached = self._status = (key, study_status.status(self.session, reg), time.monotonic())
            return {**cached[1], "up_to_date": cached[0] == key}

    def set_notice(self, text: str, busy: bool, over: bool = False) -> None:
        """What the loop driving this study does now (`busy`: working, e.g. training); until `over`, a done page
        looks again by itself, since the loop may reopen the study with new drives."""
        with self.lock:
            self.notice = {"text": str(text), "busy": bool(busy), "over": bool(over)}

    def grow(self, drives: Any, more: int, min_answers: int, note: dict[str, Any],
             optimizer: str | None = None) -> dict[str, Any]:
        """Add a loop round's drives to the pool (None: only the budget) so that `more` answers follow, chosen by
        `optimizer` (None: the one in use); the media of the earlier drives stay (keyed by each drive's own
        fingerprint)."""
        with self.lock:
            s = self.session
            rec = s.grow(drives, budget=s.n_answered + more, min_answers=min_answers, note=note, optimizer=optimizer)
            old = None
            if drives is not None:
                old, self.media = self.media, MediaCache(s.trajset, self._media_dir, time_model=self.time_model)
            self.finished.clear()
            q = None if self.several else s.ask()
        if old is not None:
            old.stop()
        self.media.warm(_pending_drives(q, s))
        return rec

    def _warm_belief(self) -> None:
        """Compile the belief update before the first answer (session.warm_up is pure; it runs outside the lock)."""
        with self.lock:
            if self.session.done:
                return
        t = time.perf_counter()
        try:
            self.session.warm_up()
        except Exception:  # only a warm-up: the real update reports its own errors
            log.exception("warming up the belief update failed")
            return
        log.info("belief update compiled in %.1f s", time.perf_counter() - t)

    def summary(self, i: int) -> dict[str, Any]:
        if i not in self._summaries:
            self._summaries[i] = summarize(self.session.trajset, i, self.media.goal_xy(i))
        return self._summaries[i]

    def finish_study(self) -> None:
        """The study is done: write weights.json (idempotent)."""
        try:
            self.session.write_weights()
        except Exception:  # the page still shows the estimate; the error is in the log
            log.exception("writing weights.json failed")
        self.finished.set()

    def _rewrite_weights(self) -> None:
        """After an undo, a weights.json already written must describe the answers now on disk."""

        if (self.session.run_dir / WEIGHTS).is_file():
            try:
                self.session.write_weights()
            except Exception:  # the answers are safe in the logs; the error is in the log
                log.exception("rewriting weights.json after an undo failed")

    def _estimate(self) -> tuple[dict[str, Any] | None, dict[str, Any] | None]:
        """The estimate the chart draws, and the trust panel: expected cosine, each weight's sign certainty, and how
        far the stopping rule is."""

        try:
            est = self.session.estimate()
        except Exception:
            log.exception("the session gave no estimate")
            return None, None
        s = self.session
        chart = {"names": list(est.names), "mean": [float(v) for v in est.mean], "std": [float(v) for v in est.std],
                 "person": _person_json(getattr(est, "person", None)), "attention_checks": self._checks_json()}
        weights, notes = [], set_meta.feature_notes(s.trajset.meta, est.names)
        for j, name in enumerate(est.names):
            p = float(est.sign_probability[j])
            weights.append({
                "name": name,
                "mean": float(est.mean[j]),
                "reference": math.isnan(p),
                "sign_probability": None if math.isnan(p) else round(p, 3),
                "determined": (not math.isnan(p)) and p >= SIGN_CONFIDENCE,
                "note": notes.get(name),
            })
        trust = {
            "expected_cosine": round(float(est.expected_cosine), 4),
            "stop_at": s.config.stop_at,
            "target_met": bool(s.target_met),
            "more_answers": s.more_answers,  # the stopping rule's "about N more answers"
            "sign_confidence": SIGN_CONFIDENCE,
            "weights": weights,
        }
        return chart, trust

    def _checks_json(self) -> dict[str, int] | None:
        """The attention checks' counts so far (None with checks off)."""
        s = self.session
        if not getattr(s.config, "check_every", 0):
            return None
        c = s.attention_checks()
        return {"asked": len(c.asked), "answered": len(c.answered), "passed": len(c.passed), "failed": len(c.failed)}

    def _page_file(self, participant: str | None = None) -> Path | None:
        """page.json, or a participant's page-NAME.json."""
        if self.run_dir is None:
            return None
        return Path(self.run_dir) / (PAGE if participant is None else f"page-{participant}.json")

    def page_prefs(self, participant: str | None = None) -> dict[str, Any]:
        path = self._page_file(participant)
        try:
            d = json.loads(path.read_text()) if path is not None else {}
        except (OSError, ValueError):
            d = {}
        return {"instructions_seen": bool(d.get("instructions_seen", False)) if isinstance(d, dict) else False}

    def set_page_prefs(self, body: PageBody, participant: str | None = None) -> None:
        path = self._page_file(participant)
        if path is not None:
            with self.lock:
                atomic_write_json(path, {**self.page_prefs(participant), **body.model_dump()})

    def _stopping(self) -> dict[str, Any]:
        """When the study stops: stop_at (None: after n_queries), why it stopped, and the expected cosine now."""
        s = self.session
        stop_at = s.config.stop_at
        return {
            "stop_at": None if stop_at is None else float(stop_at),
            "stopped_because": s.stopped_because,
            "expected_cosine": round(float(s.expected_cosine), 4),
        }

    def state(self, participant: str | None = None) -> dict[str, Any]:
        """Everything `participant`'s page shows now (session calls under the lock; media outside it)."""
        prefs = self.page_prefs(participant)
        with self.lock:
            s = self.session
            q = s.ask(participant)
            chart, trust = self._estimate()
            closed = self.closed.is_set()
            out: dict[str, Any] = {
                "n_answered": int(s.n_answered),
                "n_skipped": int(s.n_skipped),
                "n_queries": int(s.n_queries),
                "done": bool(s.done),
                "closed": closed,
                "continued": bool(s.continued),
                "can_continue": bool(s.can_continue and not closed),  # the stopping rule's, while the page is open
                "can_finish": bool(s.can_finish and not closed),
                "run_dir": str(self.run_dir) if self.run_dir is not None else None,
                **prefs,
                **self._stopping(),
                "weak": bool(s.config.weak),
                "n_trajectories": int(s.trajset.n),
                "optimizer": str(s.config.optimizer),
                "belief": str(s.config.belief),
                "fast_forward": float(self.time_model.fast_forward),
                "estimate": chart,
                "trust": trust,
                "town": self.media.town_info(),
                "query": None,
                "notice": dict(self.notice) if self.notice is not None else None,
                "participant": participant,
            }
            if participant is not None:  # their own count beside the study's
                out["n_answered_by_you"] = sum(1 for w in s.answered_by() if w == participant)
            if q is not None:
                out["query"] = {"id": int(q.id), "a": int(q.a), "b": int(q.b),
                                "modelled_seconds": round(float(s.modelled_seconds(q)), 2)}
        if q is not None:
            out["query"]["trajectories"] = [self.trajectory(int(q.a)), self.trajectory(int(q.b))]
        if out["done"]:
            out["weights_url"] = "api/weights.json"
            with self.lock:
                out["weights"] = self.session.weights_json()
        return out

    def trajectory(self, i: int) -> dict[str, Any]:
        m = self.media.manifest(i)
        views = {name: {**v, "url": f"media/{i}/{v['file']}"} for name, v in m.get("views", {}).items()}
        media = {k: v for k, v in m.items() if k not in MANIFEST_PRIVATE}
        media.update(n_frames=m.get("n_frames", 0), frame_dt_s=m.get("frame_dt_s", 0.0),
                     duration_s=m.get("duration_s", 0.0), crawl_s=m.get("crawl_s", []), views=views)
        return {"index": i, "summary": self.summary(i), "media": media}

    def answer(self, body: AnswerBody, participant: str | None = None) -> None:
        with self.lock:
            s = self.session
            if body.answer == 0 and not s.config.weak:
                raise HTTPException(
                    422, "'about the same' (0) is not allowed in this study: answer +1 (A) or -1 (B)"
                )
            self._check_pending(body.query_id, participant)
            try:
                s.tell(body.query_id, body.answer, seconds=body.seconds, participant=participant)
            except AnswerError as exc:
                raise HTTPException(409, f"answer refused: {exc}") from exc
            if s.done:
                self.finish_study()
            else:
                self.finished.clear()
        took = "" if body.seconds is None else f" after {body.seconds:.1f} s"
        log.info("query %d answered %+d%s%s", body.query_id, body.answer, took,
                 f" by {participant}" if participant else "")

    def _check_pending(self, query_id: int | None, participant: str | None = None) -> None:
        """409 with a message for people unless query_id is the participant's pending query (call under the
        lock)."""
        if self.closed.is_set():
            raise HTTPException(409, CLOSED)
        q = self.session.ask(participant)
        if q is None and query_id is not None:
            raise HTTPException(409, "The study is already complete — this tab was out of date; it now shows the "
                                     "weights (nothing was changed).")
        if (None if q is None else q.id) != query_id:
            log.info("refused a request for query %s: the pending query is %s", query_id, None if q is None else q.id)
            raise HTTPException(409, STALE)

    def skip(self, body: SkipBody, participant: str | None = None) -> None:
        with self.lock:
            s = self.session
            self._check_pending(body.query_id, participant)
            try:
                s.skip(body.query_id, seconds=body.seconds, participant=participant)
            except AnswerError as exc:
                raise HTTPException(409, f"skip refused: {exc}") from exc
            if s.done:
                self.finish_study()
        log.info("query %d skipped (can't tell)", body.query_id)

    def go_on(self, body: StudyBody, participant: str | None = None) -> None:
        """The person answers on past the stopping target."""

        with self.lock:
            self._check_pending(body.query_id, participant)
            try:
                self.session.go_on(participant)
            except AnswerError as exc:
                raise HTTPException(409, f"Cannot go on: {exc}.") from exc
            self.finished.clear()
            self._rewrite_weights()  # no longer complete
        log.info("going on past the stopping target")

    def finish(self, body: StudyBody, participant: str | None = None) -> None:
        """Finish: end a study that went on past its target, or close a complete one; the server may then stop (a
        study of several people is served until the researcher stops it)."""

        with self.lock:
            s = self.session
            self._check_pending(body.query_id, participant)
            if not s.done:
                try:
                    s.finish(participant)
                except AnswerError as exc:
                    raise HTTPException(409, "Finishing is possible once the stopping rule holds; to pause, just "
                                             "close the tab — the study resumes where you left off.") from exc
                self.finish_study()
            if participant is None:
                self.closed.set()
        log.info("finished: %d answers", self.session.n_answered)

    def undo(self, body: UndoBody, participant: str | None = None) -> None:
        with self.lock:
            self._check_pending(body.query_id, participant)
            try:
                self.session.undo(participant)  # AnswerError when there is nothing to undo
            except AnswerError as exc:
                raise HTTPException(409, f"Undo refused: {exc}.") from exc
            self.finished.clear()
            self._rewrite_weights()
        log.info("undid the answer before query %s", body.query_id)

    def timing(self, body: TimingBody, participant: str | None = None) -> None:
        log.info("query %d: answer-to-next-query %.0f ms", body.query_id, body.roundtrip_ms)
        if self.run_dir is not None:
            extra = {"participant": participant} if participant is not None else {}
            append_jsonl(Path(self.run_dir) / "ui_timings.jsonl", {**body.model_dump(), **extra, "t": time.time()})


def create_app(session: Any, token: str, run_dir: Path | None = None,
               allowed_hosts: frozenset[str] | None = None) -> FastAPI:
    """The app for one session, behind a Guard (before any body is read): every request needs `token` (writes in
    X-Prefnav-Token; reads there, in the URL or in the cookie the page's link sets), and a body over MAX_BODY bytes
    is 413.

    With `allowed_hosts`, a request whose Host header names another host is refused (403) before it reaches any
    route, reads included: a page on another site that re-resolves its own name to 127.0.0.1 (DNS rebinding)
    sends its own name as Host, so it can neither read the current query nor the weights.
    """
    study = Study(session, token, run_dir)
    app = FastAPI(title="prefnav", docs_url=None, redoc_url=None, openapi_url=None)
    app.state.study = study
    app.add_middleware(Guard, token=token, allowed_hosts=allowed_hosts, participants=study.registry)
    _malformed_requests(app)
    _disk_full_errors(app)
    _study_routes(app, study, _token_check(study))
    _file_routes(app, study)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    return app


def _token_check(study: Study) -> Callable[..., None]:
    """The dependency every state-changing route has (besides the Guard): in X-Prefnav-Token the study's token, or an
    active participant's (constant-time compares), else 403."""
    def require_token(x_prefnav_token: str | None = Header(default=None)) -> None:
        if x_prefnav_token is None:
            raise HTTPException(403, NO_TOKEN)
        if secrets.compare_digest(x_prefnav_token.encode(), study.token.encode()):
            return
        if study.registry().by_token(x_prefnav_token) is None:
            raise HTTPException(403, NO_TOKEN)

    return require_token


def _malformed_requests(app: FastAPI) -> None:
    """A malformed request body is a 422 that names the fields and says nothing changed."""
    @app.exception_handler(RequestValidationError)
    async def malformed(request: Request, exc: RequestValidationError) -> JSONResponse:
        parts = [
            f"{'.'.join(str(p) for p in e.get('loc', ()) if p != 'body') or 'body'}: {e.get('msg')}"
            for e in exc.errors()
        ]
        return JSONResponse(
            status_code=422,
            content={"detail": "malformed request; nothing changed (" + "; ".join(parts) + ")"},
        )


DISK_FULL_PAGE = ("The disk of the machine running prefnav is full: this was not recorded (the answers before it "
                  "are saved). Free space there, then try again.")


def _disk_full_errors(app: FastAPI) -> None:
    """A full disk (ENOSPC, EDQUOT) under any route is a 507 whose detail the page shows (nothing was recorded: a
    failed append is rolled back); any other OSError stays a server error."""
    @app.exception_handler(OSError)
    async def disk_full_error(request: Request, exc: OSError) -> JSONResponse:
        if disk_full(exc) is None:
            raise exc
        log.error("%s %s: the disk is full (%s); nothing recorded", request.method, request.url.path, exc)
        return JSONResponse(status_code=507, content={"detail": DISK_FULL_PAGE})


def _study_routes(app: FastAPI, study: Study, require_token: Callable[..., None]) -> None:
    """The page, its state and the study's writes (answer, undo, skip, continue, finish, page, timing), each as the
    participant whose token the request carries (Guard); the researcher's page and its status."""
    def participant(request: Request) -> str | None:
        return study.participant_of(request.state.prefnav_who)

    @app.get("/", include_in_schema=False)
    def index(request: Request) -> Response:
        if not request.state.prefnav_who and study.several:  # the researcher's link: their page
            query = request.url.query
            return RedirectResponse(f"researcher{'?' + query if query else ''}", status_code=303)
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/state")
    def get_state(request: Request) -> dict[str, Any]:
        return study.state(participant(request))

    @app.post("/api/answer", dependencies=[Depends(require_token)])
    def post_answer(body: AnswerBody, request: Request) -> dict[str, Any]:
        who = participant(request)
        study.answer(body, who)
        return study.state(who)

    @app.post("/api/undo", dependencies=[Depends(require_token)])
    def post_undo(body: UndoBody, request: Request) -> dict[str, Any]:
        who = participant(request)
        study.undo(body, who)
        return study.state(who)

    @app.post("/api/skip", dependencies=[Depends(require_token)])
    def post_skip(body: SkipBody, request: Request) -> dict[str, Any]:
        who = participant(request)
        study.skip(body, who)
        return study.state(who)

    @app.post("/api/continue", dependencies=[Depends(require_token)])
    def post_continue(body: StudyBody, request: Request) -> dict[str, Any]:
        who = participant(request)
        study.go_on(body, who)
        return study.state(who)

    @app.post("/api/finish", dependencies=[Depends(require_token)])
    def post_finish(body: StudyBody, request: Request) -> dict[str, Any]:
        who = participant(request)
        study.finish(body, who)
        return study.state(who)

    @app.post("/api/page", dependencies=[Depends(require_token)])
    def post_page(body: PageBody, request: Request) -> dict[str, Any]:
        who = participant(request)
        study.set_page_prefs(body, who)
        return study.page_prefs(who)

    @app.post("/api/timing", dependencies=[Depends(require_token)])
    def post_timing(body: TimingBody, request: Request) -> dict[str, bool]:
        study.timing(body, participant(request))
        return {"ok": True}

    def researcher(request: Request) -> None:
        if request.state.prefnav_who:
            raise HTTPException(403, PARTICIPANTS_ONLY)

    @app.get("/researcher", include_in_schema=False, dependencies=[Depends(researcher)])
    def researcher_page() -> FileResponse:
        return FileResponse(STATIC / "researcher.html", headers={"Cache-Control": "no-store"})

    @app.get("/api/researcher", dependencies=[Depends(researcher)])
    def get_status() -> dict[str, Any]:
        return study.status()


def _file_routes(app: FastAPI, study: Study) -> None:
    """The reads of files: weights.json, each drive's media manifest and sheets, the town's background."""
    @app.get("/api/weights.json")
    def get_weights() -> Response:
        with study.lock:
            if not study.session.done:
                raise HTTPException(409, "the study is not complete yet; weights.json is written when it is")
            path = Path(study.session.write_weights())
        return FileResponse(
            path,
            media_type="application/json",
            filename="weights.json",
            headers={"Cache-Control": "no-store"},
        )

    @app.get("/api/media/{i}")
    def get_media_manifest(i: int) -> dict[str, Any]:
        """Trajectory i's media (the page prefetches these so that the next query shows at once)."""
        if not 0 <= i < study.session.trajset.n:
            raise HTTPException(404, f"no trajectory {i}")
        return study.trajectory(i)["media"]

    @app.get("/media/town.png")
    def get_town_image() -> Response:
        """The top-down background the page crops each query's view from (404 when the set names no town)."""
        f = study.media.town_file()
        if f is None:
            raise HTTPException(404, "this trajectory set names no town: the page draws the paths on a plain ground")
        headers = {"Cache-Control": "private, max-age=3600"}
        if isinstance(f, bytes):
            return Response(f, media_type="image/png", headers=headers)
        return FileResponse(f, media_type="image/png", headers=headers)

    @app.get("/media/{i}/{name}")
    def get_media(i: int, name: str) -> Response:
        if not 0 <= i < study.session.trajset.n:
            raise HTTPException(404, f"no trajectory {i}")
        study.media.manifest(i)
        f = study.media.file(i, name)
        if f is None:
            raise HTTPException(404, f"no media {name} for trajectory {i}")
        media_type = "image/png" if name.endswith(".png") else "image/jpeg"
        headers = {"Cache-Control": "private, max-age=3600"}
        if isinstance(f, bytes):
            return Response(f, media_type=media_type, headers=headers)
        return FileResponse(f, media_type=media_type, headers=headers)


def _person_json(person: Any) -> dict[str, Any] | None:
    """The inferred person model's β and lapse rate (mean, 90% interval) and the verdict's sentence on them; None for
    the fixed model."""
    if person is None:
        return None
    return {"beta": float(person.beta), "beta_90": [float(v) for v in person.beta_90], "lapse": float(person.lapse),
            "lapse_90": [float(v) for v in person.lapse_90], "line": person_line(person)}


# ----------------------------------------------------------------------------- running it
@dataclass
class RunningServer:
    """A uvicorn server on a background thread; `url` carries the token."""

    url: str
    host: str
    port: int
    token: str
    app: FastAPI
    server: Any
    thread: threading.Thread

    def stop(self, timeout: float = 10.0) -> None:
        self.server.should_exit = True
        self.thread.join(timeout)
        self.app.state.study.media.stop()

    def wait(self, until_closed: bool = False, grace_s: float = 1.0) -> None:
        """Block until the server stops, or (until_closed) until the person pressed Finish; Ctrl-C stops it."""
        closed = self.app.state.study.closed
        try:
            while self.thread.is_alive():
                if until_closed and closed.wait(0.25):
                    time.sleep(grace_s)  # let the page fetch its final state, then close
                    break
                else:
                    self.thread.join(0.25)
        except KeyboardInterrupt:
            self.stop()
            raise
        self.stop()


def _bind(host: str, port: int) -> socket.socket:
    """A listening socket on host:port; OSError (never OverflowError or a resolver error) when it cannot be had."""
    if not 0 <= int(port) <= 65535:
        raise OSError(f"port {port} is not in 0..65535")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(64)
    except (OSError, OverflowError, UnicodeError) as exc:
        sock.close()
        raise OSError(getattr(exc, "strerror", None) or str(exc)) from exc
    sock.set_inheritable(True)
    return sock


def _hosts_for(host: str, extra: Iterable[str] = ()) -> frozenset[str]:
    """The names a request's Host may give when serving on `host`: the loopback names and `extra`; bound elsewhere
    also the bind address and this machine's own names and addresses (machine_names)."""
    bound = host.strip().strip("[]").lower()
    names = LOOPBACK_NAMES | {host_name(n) for n in extra}
    return names if bound in LOOPBACK_NAMES else names | {bound} | machine_names()


def machine_names() -> frozenset[str]:
    """This machine's own names and addresses as a Host header gives them: its host name and fully qualified name,
    what they resolve to, and its interfaces' addresses (where the OS tells them cheaply; Linux: all of them)."""
    names = {socket.gethostname(), socket.getfqdn()}
    for name in list(names):
        try:
            names.update(str(info[4][0]) for info in socket.getaddrinfo(name, None))
        except (OSError, UnicodeError):
            pass
    for family, probe in ((socket.AF_INET, "192.0.2.1"), (socket.AF_INET6, "2001:db8::1")):
        try:  # a UDP socket "connected" to a documentation address: nothing is sent; its address is the route's
            with socket.socket(family, socket.SOCK_DGRAM) as s:
                s.connect((probe, 9))
                names.add(s.getsockname()[0])
        except OSError:
            pass
    try:  # Linux: each interface's IPv4 address (SIOCGIFADDR), and every IPv6 address
        import fcntl
        import struct

        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _, name in socket.if_nameindex():
                try:
                    req = struct.pack("256s", name.encode()[:15])
                    names.add(socket.inet_ntoa(fcntl.ioctl(s.fileno(), 0x8915, req)[20:24]))
                except OSError:
                    pass
        for line in Path("/proc/net/if_inet6").read_text().split("\n"):
            if line.strip():
                names.add(socket.inet_ntop(socket.AF_INET6, bytes.fromhex(line.split()[0])))
    except (OSError, ImportError, AttributeError, ValueError):
        pass
    return frozenset(host_name(n.split("%")[0]) for n in names if n)


def url_for(host: str, port: int, token: str) -> str:
    shown = {"0.0.0.0": "127.0.0.1", "::": "[::1]"}.get(host, f"[{host}]" if ":" in host else host)
    return f"http://{shown}:{port}/?token={token}"


def start_server(
    session: Any,
    host: str = "127.0.0.1",
    port: int = 0,
    *,
    token: str | None = None,
    run_dir: Path | None = None,
    allowed_hosts: Iterable[str] = (),
) -> RunningServer:
    """Start serving `session` on a background thread; returns once the socket is listening. `allowed_hosts`: names
    a request's Host may give besides this machine's (say, a reverse proxy's)."""
    import uvicorn

    token = token or secrets.token_urlsafe(16)
    allowed = _hosts_for(host, allowed_hosts)  # no DNS rebinding, on any address
    sock = _bind(host, port)  # first: a busy port fails before any thread (media, belief warm-up) has started
    app = create_app(session, token, run_dir, allowed_hosts=allowed)
    port = sock.getsockname()[1]
    # log_config=None: uvicorn logs through the loggers as they are; its own config would bind handlers to whatever
    # sys.stderr is now (a test's capture, closed later) and reconfigure the embedding program's logging
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off", log_config=None)
    server = uvicorn.Server(config)
    thread = threading.Thread(
        target=server.run, kwargs={"sockets": [sock]}, name="prefnav-serve", daemon=True
    )
    thread.start()
    deadline = time.monotonic() + 30
    while not server.started and thread.is_alive() and time.monotonic() < deadline:
        time.sleep(0.01)
    if not server.started:
        server.should_exit = True
        raise RuntimeError(f"the web server did not start on {host}:{port}")
    return RunningServer(
        url=url_for(host, port, token),
        host=host,
        port=port,
        token=token,
        app=app,
        server=server,
        thread=thread,
    )

