"""A person answering a closed loop's study in the page: the loop waits for their answers and the page shows what
the loop is doing (a policy training on the answers so far; new drives joining the pool)."""

from __future__ import annotations

from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any


class PagePerson:
    """closed_loop's person for a study served by `server` (ui.app.RunningServer): answers come from the page."""

    user = "web"

    def __init__(self, server: Any, poll_s: float = 0.5):
        self.server = server
        self.study = server.app.state.study
        self.poll_s = float(poll_s)

    def answer(self, session: Any, study_dir: Path, study: dict[str, Any], on_answer: Any) -> None:
        """Wait until the person has answered the round's queries (the study is done); the server must be up."""
        while True:
            with self.study.lock:
                done, n, total = session.done, session.n_answered, session.n_queries
            on_answer({"n_answers": n})
            if done:
                with self.study.lock:
                    self.study.finish_study()  # weights.json, also after a resume that found the round answered
                return
            if not self.server.thread.is_alive():
                raise RuntimeError(f"the page's server stopped with {n} of {total} answers; rerun the loop to resume")
            self.study.finished.wait(self.poll_s)

    def grow(self, session: Any, drives: Any, more: int, min_answers: int, note: dict[str, Any],
             optimizer: str | None = None) -> dict[str, Any]:
        return self.study.grow(drives, more, min_answers, note, optimizer)

    def locked(self) -> AbstractContextManager:
        return self.study.lock

    def notify(self, text: str, busy: bool, over: bool = False) -> None:
        self.study.set_notice(text, busy, over)

    def answers_while_training(self) -> bool:
        return True  # the page keeps asking on the pool as it is while the round's policy trains
