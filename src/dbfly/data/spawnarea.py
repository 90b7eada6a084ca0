"""Spawn-area records (meta/map_spawnarea_info.json) and the metric target rule.

A record has 18 fields: [0:3] area min, [3:6] area max, [6:9] Euler angles,
[9:12] object position, [12:16] quaternion w,x,y,z, [16] asset name, [17] scale.
The released metric ignores records with fewer than 18 fields and takes as target
field [9:12] of the record whose point [a0+1, a1+1, a2+0.5] is nearest to
mark.json's target position (PROTOCOL.md section 5).
"""
from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from dbfly.data.errors import DatasetError
from dbfly.geometry import wxyz_to_xyzw, xyzw_to_wxyz

RECORD_FIELDS = 18
# mark.json's target sits at this offset from the area's min corner in the released data.
ANCHOR_OFFSET = np.array([1.0, 1.0, 0.5])


@dataclass(frozen=True)
class SpawnRecord:
    area_min: np.ndarray  # (3,)
    area_max: np.ndarray  # (3,)
    euler: np.ndarray  # (3,) radians, as on disk
    object_position: np.ndarray  # (3,) NED: the metric target
    orientation_xyzw: np.ndarray  # (4,) converted from the file's w,x,y,z
    asset: str
    scale: float  # int on disk for most records; kept as read


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def parse_spawn_record(row: Sequence[Any], *, where: str = "", path: str | Path | None = None) -> SpawnRecord:
    """One on-disk row (>= 18 fields; extra fields ignored as the released code does)."""
    nums, asset, scale = row[:16], row[16], row[17]
    if not all(_is_number(v) for v in nums) or not isinstance(asset, str) or not _is_number(scale):
        raise DatasetError(f"spawn-area record {where} has wrong field types: {list(row)!r}", path, "bad_format")
    a = np.asarray(nums, dtype=np.float64)
    return SpawnRecord(a[0:3], a[3:6], a[6:9], a[9:12], wxyz_to_xyzw(a[12:16]), asset, scale)


def load_spawnareas(path: str | Path) -> tuple[dict[str, list[SpawnRecord]], dict[str, int]]:
    """Records per scene, and per scene the number of short (< 18 field) records skipped."""
    try:
        with open(path, encoding="utf-8") as f:
            raw = json.load(f)
    except FileNotFoundError:
        raise DatasetError("spawn-area file not found", path, "missing_file") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise DatasetError(f"invalid JSON ({e})", path, "bad_json") from None
    if not isinstance(raw, dict):
        raise DatasetError("expected an object {scene: [record, ...]}", path, "bad_format")
    records: dict[str, list[SpawnRecord]] = {}
    skipped: dict[str, int] = {}
    for scene, rows in raw.items():
        if not isinstance(rows, list) or not all(isinstance(r, list) for r in rows):
            raise DatasetError(f"scene {scene!r}: expected a list of records", path, "bad_format")
        records[scene] = [parse_spawn_record(r, where=f"{scene}[{i}]", path=path)
                          for i, r in enumerate(rows) if len(r) >= RECORD_FIELDS]
        skipped[scene] = sum(len(r) < RECORD_FIELDS for r in rows)
    return records, skipped


def anchor_points(records: Sequence[SpawnRecord]) -> np.ndarray:
    """(N,3) points [a0+1, a1+1, a2+0.5] compared against mark.json's target."""
    if len(records) == 0:
        return np.zeros((0, 3))
    return np.stack([r.area_min for r in records]) + ANCHOR_OFFSET


def nearest_anchor(anchors: np.ndarray, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Index and distance of the nearest anchor for each target; targets (...,3).

    Ties go to the first record, as the released loop's strict '<' does.
    """
    anchors = np.asarray(anchors, dtype=np.float64)
    if len(anchors) == 0:
        raise ValueError("no spawn-area records to match against")
    t = np.asarray(targets, dtype=np.float64)
    d = np.linalg.norm(t[..., None, :] - anchors, axis=-1)  # (..., N)
    idx = np.argmin(d, axis=-1)
    return idx, np.take_along_axis(d, idx[..., None], -1)[..., 0]


def resolve_target(records: Sequence[SpawnRecord], mark_target_position) -> tuple[SpawnRecord, int, float]:
    """The record matching mark.json's target; the metric target is its object_position.

    The index is into ``records`` (the valid records of the scene, short ones excluded).
    """
    idx, dist = nearest_anchor(anchor_points(records), mark_target_position)
    return records[int(idx)], int(idx), float(dist)


def spawnarea_record_row(record: SpawnRecord) -> list:
    """On-disk row: quaternion back to w,x,y,z order."""
    nums = np.concatenate([record.area_min, record.area_max, record.euler, record.object_position,
                           xyzw_to_wxyz(record.orientation_xyzw)])
    scale = record.scale if isinstance(record.scale, int) else float(record.scale)
    return [float(v) for v in nums] + [str(record.asset), scale]


def spawnarea_rows(spawnareas: dict[str, Sequence[SpawnRecord]]) -> dict[str, list[list]]:
    return {scene: [spawnarea_record_row(r) for r in recs] for scene, recs in spawnareas.items()}


def write_json_atomic(path: str | Path, obj: Any) -> None:
    """Write JSON through a temporary file so an interrupted write leaves no truncated file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f)
    os.replace(tmp, path)


def write_spawnareas(path: str | Path, spawnareas: dict[str, Sequence[SpawnRecord]]) -> None:
    write_json_atomic(path, spawnarea_rows(spawnareas))
