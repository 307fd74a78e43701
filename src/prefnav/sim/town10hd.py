"""`prefnav/Town10HD-v0`: CARLA's Town10HD, the paper's map, embedded — the same episode contract, six features,
camera and top-down render as the procedural town, on a CPU, without the carla client at run time.

The town ships precomputed in `prefnav/maps/Town10HD.town.npz` (built once from the packaged OpenDRIVE file by
`python -m prefnav.maps.build_town10hd`, which needs the `carla` client; see that module for how): the real lane
geometry at 0.25 m per pixel; driving lanes drivable (ROAD, with their MARKING lines); shoulders (kerbs), sidewalks
and everything beyond them obstacles (blocked); seeded buildings and trees beyond the sidewalks (the file has none).

Frame: prefnav's right-handed frame (x, −y of CARLA's, as `carla_route` uses), shifted by `origin_m` so the raster
starts at (0, 0): `carla_to_town(x, −y)` = (x, −y) − origin_m. A route planned on the carla.Map by `carla_route` lines
up with the raster after that shift.

Start and goal points (the paper's "predetermined set"): `town.spawn`, 136 points, fixed and ordered by (OpenDRIVE
road id, lane id, s): every 20 m along every driving lane (±1, ±2) of every road outside the junctions, at least 6 m
from the road's ends, facing along the lane, kept where the car's footprint is clear (`spawn_road_lane` gives each
one's road and lane). Reset options `{"start": i, "goal": j}` index it; otherwise pairs ≥ min_start_goal_dist_m
apart are drawn.

Road graph (`node_xy`, `edges`, `edge_polylines`): one edge per driving lane (junction lanes included), a → b in the
driving direction, its polyline the lane's centre moved half a lane (`spec.lane_width_m` / 2) to the left, so the
modular driver's path, half a lane to the right of the edges it drives, runs on the lane centres; nodes join each
lane's end to its successors' entries. The town says its edges are directed (`Town.directed`: a lane is never driven
backwards) and carries its lane changes (`lane_change_edges`: from lane, to the lane beside it on the same road and in
the same direction, where the marking allows a change; `lane_change_window_m`: where along the from lane). The modular
driver (policies/modular.py) searches forward along lane successors and lane changes; every spawn pair has a route.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

from prefnav.sim import map_files
from prefnav.sim.env import TownEnv
from prefnav.sim.episode_config import EpisodeConfig
from prefnav.sim.town import DRIVABLE_CLASSES, Town, TownSpec

NPZ_NAME = "Town10HD.town.npz"
FORMAT_VERSION = 2

__all__ = ["Town10HDConfig", "Town10HDEnv", "carla_to_town", "load_town10hd", "load_town10hd_arrays"]


@functools.lru_cache(maxsize=1)
def load_town10hd_arrays() -> dict[str, np.ndarray]:
    """The packaged npz's arrays (read-only), checked for format and against the packaged xodr's sha256."""
    with resources.files(map_files.PACKAGE).joinpath(NPZ_NAME).open("rb") as f, np.load(f) as z:
        arrays = {k: z[k] for k in z.files}
    if int(arrays["format_version"]) != FORMAT_VERSION:
        raise ValueError(f"{NPZ_NAME} has format {int(arrays['format_version'])}, expected {FORMAT_VERSION}: rebuild "
                         f"it with python -m prefnav.maps.build_town10hd")
    if str(arrays["xodr_sha256"]) != map_files.expected_sha256("Town10HD"):
        raise ValueError(f"{NPZ_NAME} was built from another Town10HD.xodr: rebuild it with "
                         f"python -m prefnav.maps.build_town10hd")
    for a in arrays.values():
        a.setflags(write=False)
    return arrays


@functools.lru_cache(maxsize=1)
def load_town10hd() -> Town:
    """The embedded Town10HD as a `Town` (cached; arrays read-only and shared by every env). No carla needed."""
    a = load_town10hd_arrays()
    off = a["edge_offsets"]
    polys = tuple(a["edge_points"][off[i]:off[i + 1]] for i in range(len(off) - 1))
    blocked = ~np.isin(a["semantic"], DRIVABLE_CLASSES)
    blocked[0, :] = blocked[-1, :] = blocked[:, 0] = blocked[:, -1] = True
    blocked.setflags(write=False)
    lengths = np.array([float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum()) for p in polys])
    lengths.setflags(write=False)
    spec = TownSpec(seed=int(a["seed"]), lane_width_m=float(a["lane_width_m"]), mpp=float(a["mpp"]))
    return Town(spec=spec, node_xy=a["node_xy"], edges=a["edges"], edge_polylines=polys, edge_length_m=lengths,
                buildings=a["buildings"], trees=a["trees"], spawn=a["spawn"], spawn_edge=a["spawn_edge"],
                spawn_forward=a["spawn_forward"], spawn_s_m=a["spawn_s_m"], semantic=a["semantic"], blocked=blocked,
                height_m=a["height_m"], color=a["color"], extent_m=tuple(float(v) for v in a["extent_m"]),
                directed=bool(a["directed"]), lane_change_edges=a["lane_change_edges"],
                lane_change_window_m=a["lane_change_window_m"])


def carla_to_town(xy_rh: Any) -> np.ndarray:
    """Right-handed CARLA coordinates (x, −y), e.g. a `carla_route` path, → the embedded town's frame."""
    return np.asarray(xy_rh, dtype=np.float64) - load_town10hd_arrays()["origin_m"]


@dataclass(frozen=True)
class Town10HDConfig(EpisodeConfig):
    """Configuration of one Town10HDEnv: the shared camera and episode fields (the map is fixed)."""


class Town10HDEnv(TownEnv):
    """`prefnav/Town10HD-v0`: TownEnv on the embedded Town10HD (see the module docstring)."""

    config_class = Town10HDConfig

    def make_town(self, config) -> Town:
        return load_town10hd()


def make_town10hd(**kwargs: Any) -> Town10HDEnv:
    return Town10HDEnv(**kwargs)
