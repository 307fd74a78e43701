"""The embedded town simulator; importing this package registers the Gymnasium id "prefnav/Town-v0"."""

from __future__ import annotations

import gymnasium

ENV_ID = "prefnav/Town-v0"

if ENV_ID not in gymnasium.registry:
    gymnasium.register(id=ENV_ID, entry_point="prefnav.sim.env:TownEnv")
