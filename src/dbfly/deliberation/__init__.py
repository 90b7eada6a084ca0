"""The paper's section 4: corridor, decision chain, stopping, and trajectory labelling."""
from .labelling import Labels, label_arrays, label_episode, label_episodes
from .presets import PAPER, PRESETS, RELEASE, Thresholds, get_thresholds
from ..vocab import ACTIONS, CORRIDOR_STATES, DIAGNOSES, DIRECTIONS, EXCLUSIONS

__all__ = [
    "Labels", "label_arrays", "label_episode", "label_episodes", "PAPER", "RELEASE", "PRESETS",
    "Thresholds", "get_thresholds", "ACTIONS", "CORRIDOR_STATES", "DIAGNOSES", "DIRECTIONS", "EXCLUSIONS",
]
