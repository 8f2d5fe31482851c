"""Reinforcement-learning environments over the same flight loop as ``quadsim run``."""
