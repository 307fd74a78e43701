"""EpisodeConfig: the camera and episode-rule fields TownConfig and CarlaConfig share, validated once."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, TypeVar

from prefnav.config import strict_from_dict
from prefnav.features import FeatureConfig

C = TypeVar("C", bound="EpisodeConfig")

# One range for both simulators, so a config moves between them. Camera: 16-640 px a side, the town camera's range
# (a CARLA frame goes through the same observation pipeline: VAE, pixel grid, media). Field of view: 20-150 degrees,
# the range of the town camera's pinhole model (CameraParams checks the same one).
CAMERA_PX = (16, 640)
FOV_DEG = (20.0, 150.0)


@dataclass(frozen=True)
class EpisodeConfig:
    """Camera and episode settings, named and checked the same on both simulators (sim/episode.py reads them).

    Subclasses add their own fields (TownConfig: the town; CarlaConfig: the server) and stay flat JSON dicts."""

    camera: bool = True
    camera_hw: tuple[int, int] = (64, 64)
    camera_fov_deg: float = 90.0
    max_steps: int = 1000
    timeout_steps: int = 50
    timeout_speed_kmh: float = 0.05
    success_radius_m: float = 0.5
    min_start_goal_dist_m: float = 40.0
    v_low_kmh: float = 25.0
    v_high_kmh: float = 50.0

    def __post_init__(self) -> None:
        hw = tuple(int(v) for v in self.camera_hw)
        object.__setattr__(self, "camera_hw", hw)
        lo, hi = CAMERA_PX
        if len(hw) != 2 or not all(lo <= v <= hi for v in hw):
            raise ValueError(f"camera_hw must be (H, W) with {lo} <= H, W <= {hi}, got {self.camera_hw}")
        if not FOV_DEG[0] <= self.camera_fov_deg <= FOV_DEG[1]:
            raise ValueError(f"camera_fov_deg must be in [{FOV_DEG[0]:g}, {FOV_DEG[1]:g}], got {self.camera_fov_deg}")
        if self.max_steps < 1 or self.timeout_steps < 1:
            raise ValueError(f"max_steps and timeout_steps must be >= 1, got {self.max_steps}, {self.timeout_steps}")
        if not self.timeout_speed_kmh >= 0:
            raise ValueError(f"timeout_speed_kmh must be >= 0, got {self.timeout_speed_kmh}")
        if not self.min_start_goal_dist_m >= 0:
            raise ValueError(f"min_start_goal_dist_m must be >= 0, got {self.min_start_goal_dist_m}")
        self.feature_config  # noqa: B018  (validates success_radius_m and the velocity band)

    @property
    def feature_config(self) -> FeatureConfig:
        return FeatureConfig(self.success_radius_m, self.v_low_kmh, self.v_high_kmh)

    def to_dict(self) -> dict[str, Any]:
        """Flat and JSON-able (tuples as lists); from_dict reads it back."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls: type[C], d: Mapping[str, Any]) -> C:
        return strict_from_dict(cls, d)

    def replace(self: C, **changes: Any) -> C:
        return dataclasses.replace(self, **changes)
