"""'module:function' names of functions (env factories, `call:MODULE:FUNCTION` policies), resolved on use.

Below both `gymenv` (env factories) and `policies` (the call: policy), which import it; it imports no prefnav module.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any


def resolve(factory: str) -> Callable[..., Any]:
    """'module:function' → the function (so that subprocesses can rebuild an env by name); ValueError otherwise."""
    if not isinstance(factory, str):
        raise ValueError(f"env factory must be a 'module:function' string, got {factory!r}")
    module, _, attr = factory.partition(":")
    if not module or not attr:
        raise ValueError(f"env factory must look like 'module:function', got {factory!r}")
    try:
        mod = importlib.import_module(module)
    except ImportError as exc:
        raise ValueError(f"env factory {factory!r}: cannot import {module!r} ({exc})") from exc
    fn = getattr(mod, attr, None)
    if not callable(fn):
        raise ValueError(f"env factory {factory!r}: {module} has no function {attr!r}")
    return fn
