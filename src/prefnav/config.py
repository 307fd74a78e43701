"""Strict construction of config dataclasses from JSON-like mappings (an unknown key is an error, not ignored)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import Any, TypeVar

T = TypeVar("T")


def strict_from_dict(cls: type[T], data: Mapping[str, Any], what: str | None = None, *, list_known: bool = True) -> T:
    """cls(**data), refusing keys that are not fields of the dataclass cls.

    The error reads "unknown {what} keys {unknown}; known: {known}" (what defaults to the class name), or
    "unknown {what} keys: {unknown}" with list_known=False.
    """
    known = {f.name for f in dataclasses.fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(data) - known)
    if unknown:
        what = cls.__name__ if what is None else what
        if list_known:
            raise ValueError(f"unknown {what} keys {unknown}; known: {sorted(known)}")
        raise ValueError(f"unknown {what} keys: {unknown}")
    return cls(**data)


def resolve_config(cls: type[T], config: T | Mapping[str, Any] | None, overrides: Mapping[str, Any]) -> T:
    """An env's config argument: None → cls(**overrides); a mapping → strict_from_dict({**config, **overrides});
    an instance → dataclasses.replace(config, **overrides) when there are overrides."""
    if config is None:
        return cls(**overrides)
    if isinstance(config, Mapping):
        return strict_from_dict(cls, {**config, **overrides})
    return dataclasses.replace(config, **overrides) if overrides else config  # type: ignore[type-var]
