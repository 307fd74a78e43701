"""The Gymnasium ids prefnav provides, registered by `import prefnav` (entry points are strings: nothing heavy is
imported until an env is made)."""

from __future__ import annotations

ENV_ID = "prefnav/Town-v0"
CARLA_ENV_ID = "prefnav/Carla-v0"
TOWN10HD_ENV_ID = "prefnav/Town10HD-v0"
ENTRY_POINTS = {ENV_ID: "prefnav.sim.env:TownEnv", CARLA_ENV_ID: "prefnav.sim.carla_env:CarlaEnv",
                TOWN10HD_ENV_ID: "prefnav.sim.town10hd:Town10HDEnv"}


def register_envs() -> bool:
    """Register prefnav's env ids with Gymnasium; False when Gymnasium is not installed (the `sim` extra)."""
    try:
        import gymnasium  # optional: the `sim` extra
    except ImportError:
        return False
    for env_id, entry_point in ENTRY_POINTS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point=entry_point)
    return True
