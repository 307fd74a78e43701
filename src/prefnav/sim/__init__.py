"""Simulators: the embedded town ("prefnav/Town-v0", the default) and a CARLA server ("prefnav/Carla-v0"; the
`carla` client is imported only at the first reset). The ids are registered by `import prefnav`."""

from __future__ import annotations

from prefnav.registration import CARLA_ENV_ID, ENV_ID, register_envs

register_envs()

__all__ = ["CARLA_ENV_ID", "ENV_ID"]
