"""Episode types, the UAV-VLN-FOV reader/writer, samples per variant, sampling, export."""
from .episode import DIRECTIONS, EVAL_SPLITS, SPLIT_NAMES, SPLITS, Episode, Observation, Pose
from .errors import DatasetError, LoadReport, UnknownCueError
from .uav_vln_fov import EpisodeList, load_episodes, load_frame_images
from .uav_vln_fov_writer import write_episode, write_meta

__all__ = [
    "DIRECTIONS", "EVAL_SPLITS", "SPLIT_NAMES", "SPLITS", "Episode", "Observation", "Pose", "DatasetError",
    "LoadReport", "UnknownCueError", "EpisodeList", "load_episodes", "load_frame_images", "write_episode", "write_meta",
]
