"""The packaged maps' files (prefnav/maps/: NAME.xodr.gz with NAME.xodr.sha256 beside it), read and checked.

The simulator reads them from here, below `prefnav.maps` (whose builder uses the simulator), so that sim never
imports maps; `prefnav.maps` re-exports these names.
"""

from __future__ import annotations

import gzip
import hashlib
from importlib import resources
from importlib.resources.abc import Traversable

MAPS: tuple[str, ...] = ("Town10HD",)
PACKAGE = "prefnav.maps"  # the package that holds the map files (package data, not an import)


class MapChecksumError(ValueError):
    """A packaged map whose uncompressed bytes do not have the sha256 recorded beside it."""


def _file(name: str) -> Traversable:
    return resources.files(PACKAGE).joinpath(name)


def _check_name(name: str) -> None:
    if name not in MAPS:
        raise ValueError(f"no packaged map {name!r}; packaged maps: {', '.join(MAPS)}")


def expected_sha256(name: str) -> str:
    """The sha256 (hex) recorded for map `name`'s uncompressed OpenDRIVE file."""
    _check_name(name)
    return _file(f"{name}.xodr.sha256").read_text(encoding="ascii").split()[0].strip().lower()


def xodr_bytes(name: str) -> bytes:
    """Map `name`'s uncompressed OpenDRIVE bytes, checked against its recorded sha256 (MapChecksumError if not)."""
    _check_name(name)
    packed = _file(f"{name}.xodr.gz")
    try:
        data = gzip.decompress(packed.read_bytes())
    except (OSError, EOFError) as exc:  # gzip.BadGzipFile is an OSError
        raise MapChecksumError(f"packaged map {name} ({packed}) is not a readable gzip file: {exc}") from exc
    got, want = hashlib.sha256(data).hexdigest(), expected_sha256(name)
    if got != want:
        raise MapChecksumError(f"packaged map {name} ({packed}) has sha256 {got}, expected {want}: the file is "
                               f"damaged or was replaced; reinstall prefnav")
    return data


def xodr_text(name: str) -> str:
    """Map `name`'s OpenDRIVE document as text (the argument `carla.Map(name, text)` takes)."""
    return xodr_bytes(name).decode("utf-8")
