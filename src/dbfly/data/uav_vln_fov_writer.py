"""UAV-VLN-FOV on disk: the episode writer (the layout the reader, uav_vln_fov.py, reads)."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Sequence

import numpy as np

from .episode import DIRECTIONS, SPLITS, Episode
from .errors import DatasetError
from .spawnarea import SpawnRecord, spawnarea_rows, write_json_atomic
from .uav_vln_fov import (DOWN_DIR, FRONT_DIR, INSTRUCTION_FILE, LOG_DIR, MARK_FILE, MERGED_FILE, META_DIR, SCENE_FILE,
                          SPAWN_FILE, TRAJECTORY_KEY)
from .validate import check_trajectory, read_json

__all__ = ["episode_dir", "write_episode", "write_meta"]


def episode_dir(root: str | Path, split: str, scene: str, episode_id: str) -> Path:
    for what, name in (("split", split), ("scene", scene), ("id", episode_id)):
        if not name or "/" in name or "\\" in name or name.startswith("."):
            raise ValueError(f"episode {what} {name!r} is not a valid directory name")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; expected one of {SPLITS}")
    return Path(root) / split / scene / episode_id


def _clear(d: Path, pattern: str) -> None:
    # Stale frames from an earlier, longer write would otherwise be read as part of this one.
    for f in d.glob(pattern):
        f.unlink()


def _write_images(ep: Path, images: Sequence[tuple[np.ndarray, np.ndarray]], n_frames: int) -> None:
    from PIL import Image

    if len(images) != n_frames:
        raise ValueError(f"{len(images)} image pairs for {n_frames} frames")
    for name in (FRONT_DIR, DOWN_DIR):
        (ep / name).mkdir(exist_ok=True)
        _clear(ep / name, "*.png")
    for t, pair in enumerate(images):
        for name, img in zip((FRONT_DIR, DOWN_DIR), pair):
            img = np.asarray(img)
            if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                raise ValueError(f"frame {t} {name}: expected (H,W,3) uint8 RGB, got {img.dtype} {img.shape}")
            Image.fromarray(img, "RGB").save(ep / name / f"{t:06d}.png")


def write_episode(root: str | Path, episode: Episode, *, images: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
                  scene_json: dict | None = None, write_log: bool = True, mark_position=None) -> Path:
    """Write one episode directory; returns it. The instruction goes to meta (write_meta).

    mark.json's target is ``mark_position`` when given, else extras["mark_target_position"]
    (set by the reader), else the episode's target position.
    """
    if episode.prior not in DIRECTIONS:
        raise ValueError(f"unknown prior {episode.prior!r}; expected one of {DIRECTIONS}")
    ori = check_trajectory(episode.positions, episode.orientations)
    pos = np.asarray(episode.positions, dtype=np.float64)
    if mark_position is None:
        mark_position = episode.extras.get("mark_target_position", episode.target_position)
    mark = np.asarray(mark_position, dtype=np.float64)
    if mark.shape != (3,):
        raise ValueError(f"episode {episode.id}: mark position must be 3 numbers, got {mark_position!r}")
    if not np.all(np.isfinite(mark)) or not np.all(np.isfinite(episode.target_position)):
        raise ValueError(f"episode {episode.id}: non-finite target position")
    ep = episode_dir(root, episode.split, episode.scene, episode.id)
    ep.mkdir(parents=True, exist_ok=True)
    write_json_atomic(ep / MARK_FILE, {"object_name": episode.object_name, "target": {"position": mark.tolist()}})
    frames = [{"position": p, "orientation": q} for p, q in zip(pos.tolist(), ori.tolist())]
    write_json_atomic(ep / MERGED_FILE, {TRAJECTORY_KEY: frames})
    if write_log:
        (ep / LOG_DIR).mkdir(exist_ok=True)
        _clear(ep / LOG_DIR, "*.json")
        zeros = [0.0, 0.0, 0.0]
        for i, fr in enumerate(frames):
            state = {**fr, "linear_velocity": zeros, "angular_velocity": zeros}
            imu = {"orientation": fr["orientation"], "angular_velocity": zeros, "linear_acceleration": zeros}
            with open(ep / LOG_DIR / f"{i:06d}.json", "w", encoding="utf-8") as f:
                json.dump({"frame": i, "sensors": {"state": state, "imu": imu}}, f)
    if images is not None:
        _write_images(ep, images, len(pos))
    if scene_json is not None:
        write_json_atomic(ep / SCENE_FILE, scene_json)
    return ep


def write_meta(root: str | Path, instructions: dict[str, str],
               spawnareas: dict[str, Sequence[SpawnRecord]] | None = None, *,
               meta_dir: str | Path | None = None) -> Path:
    """Merge into meta/instruction.json (by id) and map_spawnarea_info.json (by scene); returns meta dir."""
    meta = Path(meta_dir) if meta_dir is not None else Path(root) / META_DIR
    instr_path, spawn_path = meta / INSTRUCTION_FILE, meta / SPAWN_FILE
    merged = read_json(instr_path) if instr_path.exists() else {}
    if not isinstance(merged, dict):
        raise DatasetError("expected an object {trajectory-uuid: instruction}", instr_path, "bad_format")
    merged.update(instructions)
    write_json_atomic(instr_path, merged)
    if spawnareas is not None:
        # Existing scenes keep their raw rows (short records included); given scenes are replaced.
        rows = read_json(spawn_path) if spawn_path.exists() else {}
        if not isinstance(rows, dict):
            raise DatasetError("expected an object {scene: [record, ...]}", spawn_path, "bad_format")
        rows.update(spawnarea_rows(spawnareas))
        write_json_atomic(spawn_path, rows)
    return meta
