"""Checks of the dataset files: each returns the value read or raises a DatasetError naming the file.

Numbers must be JSON numbers: np.asarray would silently turn "12.5" into 12.5 and True into
1.0, changing the expert path length and the metric's target without a word.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any, Iterable, Sequence

import numpy as np

from dbfly.data.errors import DatasetError
from dbfly.geometry import normalize_quaternion

MIN_FRAMES = 2  # a sample needs a future frame (PROTOCOL.md section 2)
# The PNG spec's last chunk (IEND, empty, fixed CRC): a file that does not end with it was cut short.
PNG_TRAILER = b"\x00\x00\x00\x00IEND\xaeB`\x82"
SHOW = 3  # how many names an error lists before "..."


def is_number(v: Any) -> bool:
    """A JSON number: int or float, not bool (a bool is an int in Python) and not a string."""
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def read_json(path: Path) -> Any:
    try:
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except FileNotFoundError:
        raise DatasetError("file not found", path, "missing_file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"invalid or truncated JSON ({e})", path, "bad_json") from None


def json_vector(value: Any, n: int, what: str, path: Path | None) -> np.ndarray:
    """A JSON array of n numbers as float64; finiteness is the caller's check (its own reason)."""
    if not isinstance(value, (list, tuple)) or len(value) != n or not all(is_number(v) for v in value):
        raise DatasetError(f"{what} must be {n} JSON numbers, got {value!r}", path, "bad_format")
    return np.asarray(value, dtype=np.float64)


def frame_pose(frame: Any, i: int, path: Path) -> tuple[np.ndarray, np.ndarray]:
    if not isinstance(frame, dict) or "position" not in frame or "orientation" not in frame:
        raise DatasetError(f"frame {i}: expected position and orientation", path, "bad_format")
    return (json_vector(frame["position"], 3, f"frame {i} position", path),
            json_vector(frame["orientation"], 4, f"frame {i} orientation", path))


def check_trajectory(positions: np.ndarray, orientations: np.ndarray,
                     paths: Sequence[Path] | Path | None = None) -> np.ndarray:
    """Validate a trajectory; returns unit orientations. ``paths``: one file, or one per frame."""
    def where(i: int) -> Path | None:
        if isinstance(paths, (list, tuple)):
            return paths[i] if i < len(paths) else None
        return paths

    pos = np.asarray(positions, dtype=np.float64)
    ori = np.asarray(orientations, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 3 or ori.shape != (len(pos), 4):
        raise DatasetError(f"trajectory shapes {pos.shape}, {ori.shape}; expected (T,3), (T,4)", where(0),
                           "bad_format")
    if len(pos) < MIN_FRAMES:
        raise DatasetError(f"{len(pos)} frame(s); at least {MIN_FRAMES} are needed", where(0), "too_few_frames")
    bad = ~(np.isfinite(pos).all(1) & np.isfinite(ori).all(1))
    if bad.any():
        i = int(np.argmax(bad))
        raise DatasetError(f"frame {i}: non-finite pose {pos[i].tolist()} {ori[i].tolist()}", where(i),
                           "non_finite_pose")
    try:
        return normalize_quaternion(ori)
    except ValueError:
        i = int(np.argmin(np.linalg.norm(ori, axis=1)))
        raise DatasetError(f"frame {i}: orientation {ori[i].tolist()} has zero norm", where(i),
                           "zero_quaternion") from None


def check_scene_file(path: Path) -> None:
    """scene.json must parse at load time, so skip_invalid can skip it (images render from it later);
    about 0.7 ms an episode for the procedural benchmark's 27 kB scenes."""
    if not isinstance(read_json(path), dict):
        raise DatasetError("expected a scene object", path, "bad_format")


def _listing(paths: Sequence[Path]) -> str:
    more = f", ... ({len(paths) - SHOW} more)" if len(paths) > SHOW else ""
    return ", ".join(str(p) for p in paths[:SHOW]) + more


def check_frame_images(dirs: Iterable[Path], n_frames: int) -> None:
    """Every frame's PNG present in each view directory, each ending with the PNG trailer.

    A truncated copy is the common corruption; reading the last 12 bytes finds it at load time
    (where skip_invalid applies) without decoding, about 25 us a file on a warm local disk.
    Damage inside a file surfaces, named, when the image is read."""
    want = [f"{t:06d}.png" for t in range(n_frames)]
    for d in dirs:
        names = set(os.listdir(d))
        missing = [d / n for n in want if n not in names]
        if missing:
            raise DatasetError(f"{len(missing)} of {n_frames} frame image(s) missing: {_listing(missing)}",
                               missing[0], "missing_file")
        for n in want:
            with open(d / n, "rb") as f:
                f.seek(0, os.SEEK_END)
                size = f.tell()
                f.seek(max(0, size - len(PNG_TRAILER)))
                if f.read() != PNG_TRAILER:
                    raise DatasetError(f"truncated or not a PNG ({size} bytes, no IEND chunk at the end)", d / n,
                                       "bad_image")


def duplicate_ids(split_dir: Path, scenes: Iterable[str], listdirs) -> dict[str, list[Path]]:
    """Episode ids found in more than one scene of a split: id -> its directories."""
    seen: dict[str, list[Path]] = {}
    for scene in scenes:
        for ep_id in listdirs(split_dir / scene):
            seen.setdefault(ep_id, []).append(split_dir / scene / ep_id)
    return {k: v for k, v in seen.items() if len(v) > 1}


def missing_files(paths: Iterable[str | Path]) -> list[str]:
    return sorted({str(p) for p in paths if not Path(p).is_file()})


def require_files(paths: Iterable[str | Path], what: str) -> None:
    missing = missing_files(paths)
    if missing:
        raise DatasetError(f"{len(missing)} {what} file(s) do not exist: {_listing(missing)}", None, "missing_file")
