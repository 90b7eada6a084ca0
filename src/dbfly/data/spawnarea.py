"""Spawn-area records (meta/map_spawnarea_info.json) and the metric target rule.

A record has 18 fields: [0:3] area min, [3:6] area max, [6:9] Euler angles,
[9:12] object position, [12:16] quaternion w,x,y,z, [16] asset name, [17] scale.
The released metric ignores records with fewer than 18 fields and takes as target
field [9:12] of the record whose point [a0+1, a1+1, a2+0.5] is nearest to
mark.json's target position (PROTOCOL.md section 5).
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from dbfly.data.errors import DatasetError
from dbfly.data.validate import is_number
from dbfly.geometry import wxyz_to_xyzw, xyzw_to_wxyz

RECORD_FIELDS = 18
# mark.json's target sits at this offset from the area's min corner in the released data.
ANCHOR_OFFSET = np.array([1.0, 1.0, 0.5])
# Farthest accepted distance from mark.json's target to its matched anchor (data.max_target_match_m).
# In the released metadata (shared/data, measured) every area is 2 x 2 x 1 m, neighbouring anchors of a
# scene are 23 m apart (median) and scenes span 0.1-2.9 km; mark.json's target sits on its anchor
# (PROTOCOL.md section 5; no mark.json is shared to measure), and even a mark placed at the object
# instead would be within 11 m for 95% of records. The procedural benchmark matches at 0 m exactly.
# 50 m admits any such offset, yet refuses a mark from another scene or frame (the 2.7 km case).
DEFAULT_MAX_TARGET_MATCH_M = 50.0

OnInvalid = Callable[[str, int, Sequence[Any], DatasetError], None]


@dataclass(frozen=True)
class SpawnRecord:
    area_min: np.ndarray  # (3,)
    area_max: np.ndarray  # (3,)
    euler: np.ndarray  # (3,) radians, as on disk
    object_position: np.ndarray  # (3,) NED: the metric target
    orientation_xyzw: np.ndarray  # (4,) converted from the file's w,x,y,z
    asset: str
    scale: float  # int on disk for most records; kept as read


def parse_spawn_record(row: Sequence[Any], *, where: str = "", path: str | Path | None = None) -> SpawnRecord:
    """One on-disk row (>= 18 fields; extra fields ignored as the released code does)."""
    nums, asset, scale = row[:16], row[16], row[17]
    if not all(is_number(v) for v in nums) or not isinstance(asset, str) or not is_number(scale):
        raise DatasetError(f"spawn-area record {where} has wrong field types: {list(row)!r}", path, "bad_format")
    a = np.asarray(nums, dtype=np.float64)
    if not (np.isfinite(a).all() and math.isfinite(scale)):
        raise DatasetError(f"spawn-area record {where} has non-finite fields: {list(row)!r}", path,
                           "non_finite_spawn_record")
    return SpawnRecord(a[0:3], a[3:6], a[6:9], a[9:12], wxyz_to_xyzw(a[12:16]), asset, scale)


def raw_anchor(row: Sequence[Any]) -> np.ndarray | None:
    """The anchor of a rejected row when its area min is usable, else None (it cannot be matched)."""
    head = list(row[:3])
    if len(head) == 3 and all(is_number(v) for v in head) and np.isfinite(head).all():
        return np.asarray(head, dtype=np.float64) + ANCHOR_OFFSET
    return None


def load_spawnareas(path: str | Path, *, on_invalid: OnInvalid | None = None
                    ) -> tuple[dict[str, list[SpawnRecord]], dict[str, int]]:
    """Records per scene, and per scene the number of short (< 18 field) records skipped.

    A bad record (wrong types, non-finite numbers) raises, naming it as Scene[i] (i counts every
    row of the scene); with ``on_invalid`` it is left out and passed to on_invalid(scene, i, row, err).
    """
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
        records[scene] = []
        for i, r in enumerate(rows):
            if len(r) < RECORD_FIELDS:
                continue
            try:
                records[scene].append(parse_spawn_record(r, where=f"{scene}[{i}]", path=path))
            except DatasetError as e:
                if on_invalid is None:
                    raise
                on_invalid(scene, i, r, e)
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


@dataclass
class SceneTargets:
    """A scene's valid spawn records with their anchors, and the anchors of its rejected records."""

    records: list[SpawnRecord] = field(default_factory=list)
    rejected: list[tuple[str, np.ndarray]] = field(default_factory=list)  # ("Scene[i]", anchor)

    def __post_init__(self):
        self.anchors = anchor_points(self.records)


def match_target(targets: SceneTargets, mark_pos: np.ndarray, max_m: float | None,
                 mark_path: Path) -> tuple[int, float] | None:
    """(record index, distance) of mark.json's target; None when the scene has no record.

    Refused: a nearest record that was rejected (its target is unknown; a tie too, since the
    released loop might have picked it), and a match farther than ``max_m`` (None: no limit)."""
    ep_id = mark_path.parent.name
    idx, dist = nearest_anchor(targets.anchors, mark_pos) if targets.records else (None, np.inf)
    if targets.rejected:
        bad = [float(np.linalg.norm(mark_pos - a)) for _, a in targets.rejected]
        k = int(np.argmin(bad))
        if bad[k] <= dist:
            raise DatasetError(f"episode {ep_id}: its nearest spawn-area record, {targets.rejected[k][0]} "
                               f"({bad[k]:.1f} m away), was rejected, so its target is unknown", mark_path,
                               "invalid_spawn_record")
    if idx is None:
        return None
    if max_m is not None and dist > max_m:
        raise DatasetError(f"episode {ep_id}: target {np.asarray(mark_pos).tolist()} is {float(dist):.1f} m from "
                           f"the nearest spawn-area record ({targets.records[int(idx)].asset}, record {int(idx)} of "
                           f"the scene); data.max_target_match_m = {max_m:g}", mark_path, "target_too_far")
    return int(idx), float(dist)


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
