"""The modular driver's routes between a town's spawn points: the lane path, and every pair's length (computed, or
read from the table shipped beside a packaged map).

`route_lengths(town)` is the (n, n) lane-path length of the modular driver's route from spawn i to spawn j. On
Town10HD that is 18,360 route searches (about 25 s of CPU), so the table ships as `prefnav/maps/NAME.routes.npz`
and is used only when its fingerprint, a sha256 of everything the search reads and of `ROUTES_VERSION`, is the
town's own; any other town, or a changed search, computes it. Rebuild the shipped tables with
`python -m prefnav.rl.routes`.

File format (npz): `format_version` (int), `fingerprint` (str, 64 hex digits), `lengths` ((n, n) float64, ≥ 0,
inf where no route exists and on the diagonal).
"""

from __future__ import annotations

import hashlib
import io
from collections.abc import Sequence
from importlib import resources
from pathlib import Path

import numpy as np

from prefnav.policies.modular import lane_path, route_edges
from prefnav.sim import map_files

FORMAT_VERSION = 1
# Bump when the route search (policies.modular's route_edges / lane_path) or compute_route_lengths changes what
# it gives: every shipped table's fingerprint then differs and the tables are computed until they are rebuilt.
ROUTES_VERSION = 1

__all__ = ["RoutesFileError", "compute_route_lengths", "read_routes", "route_lengths", "route_path",
           "shipped_route_lengths", "town_fingerprint", "write_routes"]


def route_path(town, start: int, goal: int) -> np.ndarray | None:
    """The modular driver's lane-centre path from spawn `start` to spawn `goal` (no straight tail), None when the
    town has no route between them."""

    seq = route_edges(town, int(start), int(goal))
    if seq is not None and len(seq) == 0:
        return None
    return lane_path(town, int(start), seq, goal=int(goal), extend_m=0.0)


class RoutesFileError(ValueError):
    """A route-length file that is not one (unreadable, another format, or values no route search gives)."""


def town_fingerprint(town) -> str:
    """sha256 (hex) of what the route search reads from `town` (its lane graph, lane changes, spawn points and lane
    width) and of ROUTES_VERSION."""
    h = hashlib.sha256(f"prefnav-routes:{ROUTES_VERSION}:{bool(town.directed)}:{town.spec.lane_width_m!r}".encode())
    arrays = [town.edges, town.edge_length_m, town.spawn, town.spawn_edge, town.spawn_forward, town.spawn_s_m,
              town.lane_change_edges, town.lane_change_window_m, *town.edge_polylines]
    for a in arrays:
        a = np.ascontiguousarray(a)
        h.update(f"{a.dtype.str}{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def compute_route_lengths(town, sources: Sequence[int] | None = None) -> np.ndarray:
    """The route search for every pair (the slow path): same-lane goals ahead by their arc length, the others by
    the length of the modular driver's lane path. `sources`: only these rows (the others stay inf)."""
    n = town.n_spawn
    out = np.full((n, n), np.inf)
    for i in range(n) if sources is None else sources:
        for j in range(n):
            if i == j:
                continue
            same_lane = (town.spawn_edge[i] == town.spawn_edge[j] and town.spawn_forward[i] == town.spawn_forward[j])
            ahead = (town.spawn_s_m[j] - town.spawn_s_m[i]) * (1.0 if town.spawn_forward[i] else -1.0)
            if same_lane and ahead > 0:
                out[i, j] = float(ahead)
                continue
            edges = route_edges(town, i, j)
            if edges is None:
                continue
            path = lane_path(town, i, edges, goal=j, extend_m=0.0)
            out[i, j] = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    return out


def write_routes(path: Path, lengths: np.ndarray, fingerprint: str) -> None:
    """Write a route-length file atomically."""
    from prefnav.fsio import atomic_write_bytes

    buf = io.BytesIO()
    np.savez_compressed(buf, format_version=np.int64(FORMAT_VERSION), fingerprint=np.str_(fingerprint),
                        lengths=np.asarray(lengths, np.float64))
    atomic_write_bytes(Path(path), buf.getvalue())


def read_routes(f) -> tuple[np.ndarray, str]:
    """(lengths, fingerprint) of a route-length file (a path or a binary file object), checked."""
    try:
        with np.load(f, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except (OSError, ValueError, EOFError) as e:
        raise RoutesFileError(f"not a route-length file: {e}") from e
    if set(arrays) != {"format_version", "fingerprint", "lengths"}:
        raise RoutesFileError(f"a route-length file has format_version, fingerprint and lengths, not {sorted(arrays)}")
    if arrays["format_version"].shape != () or int(arrays["format_version"]) != FORMAT_VERSION:
        raise RoutesFileError(f"route-length format {arrays['format_version']!r}, expected {FORMAT_VERSION}")
    fingerprint, lengths = str(arrays["fingerprint"]), arrays["lengths"]
    if len(fingerprint) != 64 or any(c not in "0123456789abcdef" for c in fingerprint):
        raise RoutesFileError("the fingerprint is not a sha256 in hex")
    if lengths.dtype != np.float64 or lengths.ndim != 2 or lengths.shape[0] != lengths.shape[1]:
        raise RoutesFileError(f"lengths must be a square float64 array, not {lengths.dtype} {lengths.shape}")
    if np.isnan(lengths).any() or (lengths < 0).any() or not np.isinf(np.diagonal(lengths)).all():
        raise RoutesFileError("lengths must be ≥ 0 (inf where no route) with inf on the diagonal")
    return lengths, fingerprint


def _shipped_name(map_name: str) -> str:
    return f"{map_name}.routes.npz"


def shipped_route_lengths(town) -> np.ndarray | None:
    """The shipped table whose fingerprint is `town`'s, or None (no such table: compute it)."""
    fingerprint = None
    for name in map_files.MAPS:
        source = resources.files(map_files.PACKAGE).joinpath(_shipped_name(name))
        if not source.is_file():
            continue
        fingerprint = fingerprint or town_fingerprint(town)
        with source.open("rb") as f:
            lengths, stored = read_routes(f)
        if stored == fingerprint and lengths.shape == (town.n_spawn, town.n_spawn):
            return lengths
    return None


_ROUTE_LENGTHS: dict[str, np.ndarray] = {}


def route_lengths(town) -> np.ndarray:
    """(n, n) lane-path length in metres from spawn i to spawn j without U-turns (the modular driver's route);
    inf where no route exists and on the diagonal. Shipped or computed once per town and process (read-only)."""
    key = town_fingerprint(town)
    if key not in _ROUTE_LENGTHS:
        lengths = shipped_route_lengths(town)
        lengths = compute_route_lengths(town) if lengths is None else lengths  # a fresh array either way
        lengths.setflags(write=False)
        _ROUTE_LENGTHS[key] = lengths
    return _ROUTE_LENGTHS[key]


def build_shipped(folder: Path | None = None) -> list[Path]:
    """Compute and write the table of every packaged map whose town prefnav embeds (Town10HD) into `folder`
    (default: the package's maps folder); the paths written."""
    from prefnav.sim.town10hd import load_town10hd

    towns = {"Town10HD": load_town10hd}
    target = Path(str(resources.files(map_files.PACKAGE))) if folder is None else Path(folder)
    written = []
    for name in map_files.MAPS:
        town = towns[name]()
        path = target / _shipped_name(name)
        write_routes(path, compute_route_lengths(town), town_fingerprint(town))
        written.append(path)
    return written


if __name__ == "__main__":
    for p in build_shipped():
        print(f"wrote {p}")
