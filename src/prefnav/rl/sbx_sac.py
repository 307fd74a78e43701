"""SAC on the sbx backend: SBX's JAX SAC (the SB3 API: learn loop, callbacks, replay buffers, save / load) with
two changes that keep the algorithm and remove work: the jitted update gives its train states to XLA to update in
place (buffer donation, no copy of parameters and Adam moments per step), and a stochastic action is one jitted
call (key split and sample together) instead of a key split op by op and then a sample.
"""

from __future__ import annotations

from typing import ClassVar

import jax
import numpy as np
import sbx
from sbx.sac.policies import SACPolicy as SbxSACPolicy

from prefnav.learning import jaxcache

jaxcache.enable()

_STATIC = ("cls", "gradient_steps", "policy_delay", "policy_delay_offset")
_DONATED = ("qf_state", "actor_state", "ent_coef_state", "key")


@jax.jit
def _sample_action(actor_state, observations: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(action drawn from the squashed Gaussian, the next key)."""
    key, noise_key = jax.random.split(key)
    return actor_state.apply_fn(actor_state.params, observations).sample(seed=noise_key), key


class SACPolicy(SbxSACPolicy):
    """SBX's SAC policy (actor: MLP → squashed Gaussian; twin critics) with a one-call stochastic action."""

    def _predict(self, observation: np.ndarray, deterministic: bool = False) -> np.ndarray:  # type: ignore[override]
        if deterministic or self.use_sde:
            return super()._predict(observation, deterministic=deterministic)
        action, self.key = _sample_action(self.actor_state, observation, self.key)
        return action


class SAC(sbx.SAC):
    """SBX's SAC; its update (critics, target networks, actor, entropy coefficient) donates the train states."""

    policy_aliases: ClassVar = {**sbx.SAC.policy_aliases, "MlpPolicy": SACPolicy}  # type: ignore[misc]
    # SBX 0.28's update function (the classmethod's jitted function's Python original), jitted again with donation
    _train = classmethod(jax.jit(sbx.SAC.__dict__["_train"].__func__.__wrapped__, static_argnames=_STATIC,
                                 donate_argnames=_DONATED))
