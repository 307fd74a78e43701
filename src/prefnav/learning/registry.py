"""Registry: a read-only name → implementation mapping whose lookup error lists every name it holds."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from typing import TypeVar

T = TypeVar("T")


class Registry(Mapping[str, T]):
    """Names in registration order. `str()` and `repr()` give the tuple of names (for messages and `--help`);
    `lookup(name)` is `[name]` with a ValueError "unknown {what} {name!r}; choose from (...)"."""

    def __init__(self, what: str, entries: Mapping[str, T]):
        self.what = what
        self._entries = dict(entries)

    def __getitem__(self, name: str) -> T:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __repr__(self) -> str:
        return repr(self.names)

    __str__ = __repr__

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._entries)

    def lookup(self, name: str) -> T:
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise ValueError(f"unknown {self.what} {name!r}; choose from {self.names}") from None
