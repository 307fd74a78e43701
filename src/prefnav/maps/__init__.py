"""Road networks shipped with prefnav: CARLA's Town10HD, the paper's map, as ASAM OpenDRIVE (MIT, CARLA project).

Each map NAME is `NAME.xodr.gz` with `NAME.xodr.sha256` (the sha256 of the uncompressed file) beside it; CARLA's
licence, `LICENSE-CARLA-maps.txt`, travels with them. `xodr_text(NAME)` reads and checks a map;
`carla_map(NAME)` builds a `carla.Map` from it offline (the `carla` client, no server).
"""

from __future__ import annotations

from typing import Any

from prefnav.sim.map_files import (  # the files' reading and checks live below sim, which reads them too
    MAPS,
    MapChecksumError,
    _file,
    expected_sha256,
    xodr_bytes,
    xodr_text,
)

__all__ = ["LICENSE_FILE", "MAPS", "MapChecksumError", "carla_map", "expected_sha256", "license_text", "xodr_bytes",
           "xodr_text"]

LICENSE_FILE = "LICENSE-CARLA-maps.txt"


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
