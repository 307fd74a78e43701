"""Road networks shipped with prefnav: CARLA's Town10HD, the paper's map, as ASAM OpenDRIVE (MIT, CARLA project).

Each map NAME is `NAME.xodr.gz` with `NAME.xodr.sha256` (the sha256 of the uncompressed file) beside it; CARLA's
licence, `LICENSE-CARLA-maps.txt`, travels with them. `xodr_text(NAME)` reads and checks a map;
`carla_map(NAME)` builds a `carla.Map` from it offline (the `carla` client, no server).
"""

from __future__ import annotations

import gzip
import hashlib
from importlib import resources
from importlib.resources.abc import Traversable
from typing import Any

MAPS: tuple[str, ...] = ("Town10HD",)
LICENSE_FILE = "LICENSE-CARLA-maps.txt"


class MapChecksumError(ValueError):
    """A packaged map whose uncompressed bytes do not have the sha256 recorded beside it."""


def _file(name: str) -> Traversable:
    return resources.files(__name__).joinpath(name)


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


def license_text() -> str:
    """The CARLA project's MIT licence that covers the packaged maps."""
    return _file(LICENSE_FILE).read_text(encoding="utf-8")


def carla_map(name: str) -> Any:
    """A `carla.Map` of packaged map `name`, built offline by the carla client (no server needed)."""
    text = xodr_text(name)
    try:
        import carla
    except ImportError as exc:
        raise ImportError(f"building the {name} map needs the CARLA client: pip install 'prefnav[carla]' "
                          f"({exc})") from exc
    return carla.Map(name, text)
