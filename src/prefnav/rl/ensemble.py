"""A snapshot ensemble: a finished run's kept candidates and its final model drive together, each decision the mean
of their deterministic actions (rl.select keeps the candidates: EvalConfig.keep_candidates)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from prefnav.rl.select import FINAL, final_step, kept_snapshots, run_candidates


class MeanAction:
    """Models that act together: `predict` returns the mean of their deterministic actions (the model API that
    rl.evaluate drives), clipped to the action space's bounds."""

    def __init__(self, models: Sequence, names: Sequence[str] = ()):
        if not models:
            raise ValueError("an ensemble needs at least one model")
        spaces = {(m.action_space.shape, tuple(np.ravel(m.action_space.low)), tuple(np.ravel(m.action_space.high)))
                  for m in models}
        if len(spaces) != 1:
            raise ValueError("the ensemble's models act in different action spaces")
        self.models, self.names = list(models), list(names)
        self.action_space = models[0].action_space

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = True):
        actions = [m.predict(observation, deterministic=True)[0] for m in self.models]
        mean = np.mean(actions, axis=0)
        return np.clip(mean, self.action_space.low, self.action_space.high).astype(np.float32), None


def snapshot_members(folder: Path) -> list[Path]:
    """The kept candidates (step order) and the final model of the run in `folder`, the final model left out when a
    kept snapshot is of its step (the same policy but for the last update: rl.select's candidates); ValueError when
    it kept none or has not finished."""
    folder = Path(folder)
    if not kept_snapshots(folder):
        raise ValueError(f"{folder} kept no candidate snapshots (EvalConfig.keep_candidates 0): an ensemble needs them")
    if not (folder / FINAL).is_file():
        raise ValueError(f"{folder} has no {FINAL}: the run has not finished")
    return [folder / c.name for c in run_candidates(folder, final_step(folder))]


def load_snapshot_ensemble(run) -> MeanAction:
    """The snapshot ensemble of a finished run (a run_folder.TrainedRun)."""
    members = snapshot_members(run.folder)
    return MeanAction([run.load_model(p) for p in members], [str(p.relative_to(run.folder)) for p in members])
