"""prefnav: reward functions from human preferences (MI queries, NUTS belief) and RL driving on them.

What a researcher uses is importable from here (loaded on first use, so `import prefnav` stays light):

    from prefnav import PreferenceSession, SessionConfig, SoftmaxUser, TrajectorySet, run_simulated

`import prefnav` also registers the Gymnasium ids "prefnav/Town-v0" and "prefnav/Carla-v0".
"""

from __future__ import annotations

import importlib
from typing import Any

from prefnav.registration import CARLA_ENV_ID, ENV_ID, register_envs

__version__ = "0.1.0"

# public name → the module that defines it (or (module, its name there))
_EXPORTS: dict[str, str | tuple[str, str]] = {
    "TrajectorySet": "prefnav.trajectory",
    "synthetic_set": "prefnav.trajectory",
    "PreferenceSession": "prefnav.session",
    "SessionConfig": "prefnav.session",
    "Query": "prefnav.session",
    "Estimate": "prefnav.session",
    "AnswerError": "prefnav.session",
    "RunFolderError": "prefnav.session",
    "SoftmaxUser": "prefnav.learning.users",
    "run_simulated": "prefnav.simulated_person",
    "OPTIMIZERS": "prefnav.querying.acquisition",
    "BELIEFS": "prefnav.learning.belief",
    "BATCH_METHODS": "prefnav.querying.batch",
    "FEATURE_NAMES": "prefnav.features",
    "PERSONAS_RAW": "prefnav.features",
    "verdict": "prefnav.verdict",
    "RewardWeights": "prefnav.weights_file",
    "load_weights": "prefnav.weights_file",
}

__all__ = ["CARLA_ENV_ID", "ENV_ID", "__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    where = _EXPORTS.get(name)
    if where is None:
        raise AttributeError(f"module 'prefnav' has no attribute {name!r}")
    module, attr = where if isinstance(where, tuple) else (where, name)
    value = getattr(importlib.import_module(module), attr)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))


register_envs()
