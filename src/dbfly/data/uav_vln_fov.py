"""UAV-VLN-FOV on disk: the episode reader and frame images (PROTOCOL.md section 5); the writer is
uav_vln_fov_writer.py.

    ROOT/{train,test,unobject,unscene}/<Scene>/<uuid>/
        mark.json, merged_data.json, log/%06d.json, frontcamera/ downcamera/ (PNG, RGB),
        scene.json (procedural episodes: images are rendered lazily from it)
    ROOT/meta/instruction.json, ROOT/meta/map_spawnarea_info.json

Trajectory source: merged_data.json's ``trajectory_raw_detailed`` wins over log/*.json,
because the released metric takes the expert path length L from it (and one file per
episode reads far faster than hundreds). log/ is used only when merged_data.json is
absent; when both exist and their frame counts differ the load report counts a
``trajectory_length_mismatch`` warning.
"""
from __future__ import annotations

import zlib
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import numpy as np

from dbfly.data.episode import SPLITS, Episode
from dbfly.data.errors import SKIP_REASONS, WARNING_KINDS, DatasetError, LoadReport, UnknownCueError
from dbfly.data.instructions import parse_instruction
from dbfly.data.spawnarea import (DEFAULT_MAX_TARGET_MATCH_M, SceneTargets, load_spawnareas,
                                  match_target, raw_anchor)
from dbfly.data.validate import (MIN_FRAMES, check_frame_images, check_scene_file, check_trajectory,
                                 duplicate_ids, frame_pose, json_vector, read_json)

__all__ = [
    "DatasetError", "UnknownCueError", "LoadReport", "SKIP_REASONS", "WARNING_KINDS", "EpisodeList",
    "load_episodes", "read_trajectory", "load_frame_images", "set_scene_renderer", "check_trajectory", "MIN_FRAMES",
]

MARK_FILE = "mark.json"
MERGED_FILE = "merged_data.json"
TRAJECTORY_KEY = "trajectory_raw_detailed"
LOG_DIR = "log"
FRONT_DIR = "frontcamera"
DOWN_DIR = "downcamera"
SCENE_FILE = "scene.json"
META_DIR = "meta"
INSTRUCTION_FILE = "instruction.json"
SPAWN_FILE = "map_spawnarea_info.json"

SceneRenderer = Callable[[str, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]
_scene_renderer: SceneRenderer | None = None


class EpisodeList(list):
    """list[Episode] that also carries the LoadReport of the load that made it."""

    report: LoadReport


# ---------------------------------------------------------------- reading files

def read_mark(ep_dir: Path) -> tuple[str, np.ndarray]:
    """(object_name, target position) from mark.json."""
    path = ep_dir / MARK_FILE
    mark = read_json(path)
    try:
        raw_pos = mark["target"]["position"]
    except (KeyError, TypeError):
        raise DatasetError("missing target.position", path, "bad_format") from None
    pos = json_vector(raw_pos, 3, "target.position", path)
    if not np.all(np.isfinite(pos)):
        raise DatasetError(f"non-finite target position {raw_pos!r}", path, "non_finite_target")
    name = mark.get("object_name", "")
    if not isinstance(name, str):
        raise DatasetError(f"object_name must be a string, got {name!r}", path, "bad_format")
    return name, pos


def _log_files(ep_dir: Path) -> list[Path]:
    d = ep_dir / LOG_DIR
    return sorted(d.glob("*.json")) if d.is_dir() else []


def _read_log(files: Sequence[Path]) -> tuple[list[tuple[np.ndarray, np.ndarray]], list[Path]]:
    """Poses of log/*.json sorted by their "frame" field (file name when absent)."""
    rows = []
    for f in files:
        d = read_json(f)
        try:
            state = d["sensors"]["state"]
        except (KeyError, TypeError):
            raise DatasetError("missing sensors.state", f, "bad_format") from None
        frame = d.get("frame", f.stem)
        try:
            frame = int(frame)
        except (TypeError, ValueError):
            raise DatasetError(f"frame index {frame!r} is not an integer", f, "bad_format") from None
        rows.append((frame, frame_pose(state, frame, f), f))
    rows.sort(key=lambda r: r[0])
    frames = [r[0] for r in rows]
    if len(set(frames)) != len(frames):
        raise DatasetError("duplicate frame indices in log/", files[0].parent, "bad_format")
    return [r[1] for r in rows], [r[2] for r in rows]


def read_trajectory(ep_dir: str | Path) -> tuple[np.ndarray, np.ndarray, str, int]:
    """(positions (T,3), unit orientations (T,4) [x,y,z,w], source file name, number of log files)."""
    ep_dir = Path(ep_dir)
    merged, logs = ep_dir / MERGED_FILE, _log_files(ep_dir)
    if merged.exists():
        data = read_json(merged)
        if not isinstance(data, dict) or not isinstance(data.get(TRAJECTORY_KEY), list):
            raise DatasetError(f"missing list {TRAJECTORY_KEY!r}", merged, "bad_format")
        poses = [frame_pose(fr, i, merged) for i, fr in enumerate(data[TRAJECTORY_KEY])]
        paths: Sequence[Path] | Path = merged
        source = MERGED_FILE
    elif logs:
        poses, paths = _read_log(logs)
        source = LOG_DIR
    else:
        raise DatasetError(f"no trajectory: neither {MERGED_FILE} nor {LOG_DIR}/*.json", ep_dir, "missing_file")
    pos = np.array([p for p, _ in poses], dtype=np.float64).reshape(-1, 3)
    ori = np.array([q for _, q in poses], dtype=np.float64).reshape(-1, 4)
    return pos, check_trajectory(pos, ori, paths), source, len(logs)


# ---------------------------------------------------------------- loading a split

def _listdirs(d: Path) -> list[str]:
    return sorted(p.name for p in d.iterdir() if p.is_dir() and not p.name.startswith(".")) if d.is_dir() else []


def _split_dir(root: Path, split: str) -> Path:
    present = [s for s in _listdirs(root) if s != META_DIR]
    if split not in SPLITS:
        raise DatasetError(f"unknown split {split!r}; known splits: {', '.join(SPLITS)}; "
                           f"present under {root}: {', '.join(present) or 'none'}", root, "missing_file")
    d = root / split
    if not d.is_dir():
        raise DatasetError(f"split directory missing; splits present under {root}: {', '.join(present) or 'none'}",
                           d, "missing_file")
    return d


def _load_meta(meta_dir: Path, report: LoadReport,
               skip_invalid: bool) -> tuple[dict[str, Any], dict[str, SceneTargets]]:
    """instruction.json is required; map_spawnarea_info.json is optional (targets then fall back).

    A bad spawn record is an error; with skip_invalid it is counted and left out, and its anchor,
    when finite, kept so that episodes matching it are skipped rather than retargeted."""
    instr_path = meta_dir / INSTRUCTION_FILE
    instructions = read_json(instr_path)
    if not isinstance(instructions, dict):
        raise DatasetError("expected an object {trajectory-uuid: instruction}", instr_path, "bad_format")
    rejected: dict[str, list[tuple[str, np.ndarray]]] = {}

    def reject(scene: str, i: int, row: Sequence[Any], err: DatasetError) -> None:
        report.reject_spawn_record(f"{scene}[{i}]", err)
        anchor = raw_anchor(row)
        if anchor is not None:
            rejected.setdefault(scene, []).append((f"{scene}[{i}]", anchor))

    spawn_path = meta_dir / SPAWN_FILE
    records, skipped = (load_spawnareas(spawn_path, on_invalid=reject if skip_invalid else None)
                        if spawn_path.exists() else ({}, {}))
    report.spawn_records_skipped.update(skipped)
    return instructions, {s: SceneTargets(r, rejected.get(s, [])) for s, r in records.items()}


def _resolve(targets: SceneTargets, mark_pos: np.ndarray, mark_path: Path, max_m: float | None,
             extras: dict, warnings: list[str]) -> np.ndarray:
    """Metric target: the nearest spawn record's object position, else mark.json's (counted)."""
    extras["mark_target_position"] = mark_pos
    match = match_target(targets, mark_pos, max_m, mark_path)
    if match is None:
        warnings.append("target_fallback")
        return mark_pos.copy()
    idx, dist = match
    rec = targets.records[idx]
    extras.update(target_record_index=idx, target_match_distance=dist, target_asset=rec.asset,
                  target_record=rec)  # the whole record: the AirSim backend spawns the asset from it
    return rec.object_position.copy()


def _load_one(ep_dir: Path, split: str, scene: str, instructions: dict, instr_path: Path,
              targets: SceneTargets, max_m: float | None) -> tuple[Episode, list[str]]:
    warnings: list[str] = []
    raw = instructions.get(ep_dir.name)
    if not isinstance(raw, str) or not raw.strip():
        raise DatasetError(f"no instruction for trajectory {ep_dir.name} (episode {ep_dir})", instr_path,
                           "missing_instruction")
    try:
        parsed = parse_instruction(raw, path=instr_path)
    except UnknownCueError as e:
        raise UnknownCueError(f"trajectory {ep_dir.name}: {e.problem}", instr_path) from None
    if not parsed.instruction:
        raise DatasetError(f"trajectory {ep_dir.name}: instruction is only a cue: {raw!r}", instr_path,
                           "missing_instruction")
    if not parsed.cue_found:
        warnings.append("no_cue")
    object_name, mark_pos = read_mark(ep_dir)
    positions, orientations, source, n_logs = read_trajectory(ep_dir)
    if source == MERGED_FILE and n_logs and n_logs != len(positions):
        warnings.append("trajectory_length_mismatch")
    extras: dict[str, Any] = {"trajectory_source": source, "cue_found": parsed.cue_found}
    views = [ep_dir / name for name in (FRONT_DIR, DOWN_DIR)]
    if all(d.is_dir() for d in views):  # the stored PNGs are what load_frame_images reads
        check_frame_images(views, len(positions))
    for key, d in zip(("front_dir", "down_dir"), views):
        if d.is_dir():
            extras[key] = str(d)
    if (ep_dir / SCENE_FILE).is_file():
        check_scene_file(ep_dir / SCENE_FILE)
        extras["scene_path"] = str(ep_dir / SCENE_FILE)
    target = _resolve(targets, mark_pos, ep_dir / MARK_FILE, max_m, extras, warnings)
    ep = Episode(id=ep_dir.name, split=split, scene=scene, raw_instruction=raw, instruction=parsed.instruction,
                 prior=parsed.prior, target_position=target, positions=positions, orientations=orientations,
                 object_name=object_name, root=str(ep_dir), extras=extras)
    return ep, warnings


def _duplicate_error(ep_id: str, split: str, paths: list[Path]) -> DatasetError:
    return DatasetError(f"episode id {ep_id} is in {len(paths)} scenes of split {split}: "
                        + ", ".join(map(str, paths)), paths[0], "duplicate_id")


def load_episodes(root: str | Path, split: str, *, skip_invalid: bool = False, meta_dir: str | Path | None = None,
                  report: LoadReport | None = None, scenes: Iterable[str] | None = None,
                  max_target_match_m: float | None = DEFAULT_MAX_TARGET_MATCH_M) -> EpisodeList:
    """Episodes of one split, sorted by scene then id; ``.report`` holds the LoadReport.

    A corrupt episode raises DatasetError naming its file; with ``skip_invalid`` it is
    skipped and counted by reason instead. Problems with the split or the meta files
    are always raised. Ids must be unique in the split (records are keyed by split and id).
    ``max_target_match_m`` (data.max_target_match_m; None: no limit) bounds the distance
    from mark.json's target to the spawn record it is matched to.
    """
    root = Path(root)
    report = report if report is not None else LoadReport()
    split_dir = _split_dir(root, split)
    meta = Path(meta_dir) if meta_dir is not None else root / META_DIR
    instructions, spawn = _load_meta(meta, report, skip_invalid)
    report.splits.append(split)
    present = _listdirs(split_dir)
    wanted = present if scenes is None else sorted(set(scenes))
    missing = [s for s in wanted if s not in present]
    if missing:
        raise DatasetError(f"scene(s) {', '.join(missing)} not in split; present: {', '.join(present) or 'none'}",
                           split_dir, "missing_file")
    dups = duplicate_ids(split_dir, present, _listdirs)
    out = EpisodeList()
    for scene in wanted:
        targets = spawn.get(scene) or SceneTargets()
        for ep_id in _listdirs(split_dir / scene):
            try:
                if ep_id in dups:
                    raise _duplicate_error(ep_id, split, dups[ep_id])
                ep, warnings = _load_one(split_dir / scene / ep_id, split, scene, instructions,
                                         meta / INSTRUCTION_FILE, targets, max_target_match_m)
            except DatasetError as e:
                if not skip_invalid:
                    raise
                report.skip(e)
                continue
            for w in warnings:
                report.warn(w)
            out.append(ep)
    report.loaded += len(out)
    out.report = report
    return out


# ---------------------------------------------------------------- frame images

def set_scene_renderer(fn: SceneRenderer | None) -> SceneRenderer | None:
    """Register fn(scene_path, position, orientation_xyzw) -> (front, down); returns the previous one."""
    global _scene_renderer
    previous, _scene_renderer = _scene_renderer, fn
    return previous


def _read_png(path: Path) -> np.ndarray:
    from PIL import Image  # imported here: only image access needs Pillow

    if not path.is_file():
        raise DatasetError("image not found", path, "missing_file")
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB"), dtype=np.uint8)
    except (OSError, SyntaxError, ValueError, EOFError, zlib.error) as e:  # Pillow's errors for a damaged file
        raise DatasetError(f"unreadable PNG ({type(e).__name__}: {e})", path, "bad_image") from None


def load_frame_images(episode: Episode, t: int) -> tuple[np.ndarray, np.ndarray]:
    """(front, down) RGB uint8 of frame t: the PNGs when present, else the scene renderer."""
    if not 0 <= t < episode.num_frames:
        raise IndexError(f"frame {t} out of range for episode {episode.id} with {episode.num_frames} frames")
    ex = episode.extras
    if "front_dir" in ex and "down_dir" in ex:
        name = f"{t:06d}.png"
        return _read_png(Path(ex["front_dir"]) / name), _read_png(Path(ex["down_dir"]) / name)
    if "scene_path" in ex:
        if _scene_renderer is None:
            raise DatasetError("episode images must be rendered from scene.json but no renderer is registered "
                               "(dbfly.data.uav_vln_fov.set_scene_renderer)", ex["scene_path"], "missing_file")
        return _scene_renderer(ex["scene_path"], episode.positions[t], episode.orientations[t])
    raise DatasetError(f"episode {episode.id} has neither {FRONT_DIR}/ and {DOWN_DIR}/ images nor {SCENE_FILE}",
                       episode.root, "missing_file")
