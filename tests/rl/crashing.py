"""A training callback that raises at a given step: a process killed mid-run, for the resume tests."""

from stable_baselines3.common.callbacks import BaseCallback


class Crash(BaseCallback):
    """Raises RuntimeError("simulated crash") once num_timesteps reaches `at`."""

    def __init__(self, at: int):
        super().__init__()
        self.at = at

    def _on_step(self) -> bool:
        if self.num_timesteps >= self.at:
            raise RuntimeError("simulated crash")
        return True
