"""Progress callbacks: what a library pipeline reports to its driver, which owns the bars and the printing."""

from __future__ import annotations

from typing import Protocol


class Progress(Protocol):
    """`progress(name, done, total)`: the named task (a stage's steps, answers, drives) has done `done` of `total`.
    A driver draws a bar per name (commands.common.Bars); a library never prints."""

    def __call__(self, name: str, done: int, total: int, /) -> None: ...


class Log(Protocol):
    """`log(line)`: one plain-language line of what the pipeline did (a round's summary, a skipped stage)."""

    def __call__(self, line: str, /) -> None: ...
