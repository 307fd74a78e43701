"""Simulators; importing this package registers the Gymnasium ids "prefnav/Town-v0" (embedded town, the default)
and "prefnav/Carla-v0" (a CARLA server; the `carla` client is imported only at the first reset)."""

from __future__ import annotations

import gymnasium

ENV_ID = "prefnav/Town-v0"
CARLA_ENV_ID = "prefnav/Carla-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="prefnav.sim.env:TownEnv")
if CARLA_ENV_ID not in gymnasium.registry:
    gymnasium.register(id=CARLA_ENV_ID, entry_point="prefnav.sim.carla_env:CarlaEnv")
