"""RL on the learned reward: SAC / DRLNDT (sb3 or sbx), its envs, presets, training, evaluation and experiments."""

# The names of rl.presets.PRESETS, for commands that must not import the presets (torch) to build their parser;
# tests/rl/test_presets.py checks that they are the same.
TOWN_PRESET_NAMES: tuple[str, ...] = ("smoke", "cpu", "cpu-town", "cpu-town10hd", "paper")
