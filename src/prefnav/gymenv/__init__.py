"""Any Gymnasium env whose steps name their reward terms: factories, φ_t from info, rollouts into a TrajectorySet.

An env takes part when each step's info names its per-step reward terms: `info["rewards"]` (name → value,
HighwayEnv's convention; the town's envs do the same) or `info["phi"]` (numbers) with the env's `feature_names`.
"""
